/*
 * catamap_map.h - read a catamap binary distance map (C99, header only,
 * usable from C++).  Format: see catamap/export.py or README.md.
 *
 *   catamap_map m;
 *   if (catamap_map_load("map.bin", &m) != CATAMAP_OK) ...;
 *   const float *r = catamap_map_f32(&m, "r_mm");     // H x W, row-major
 *   const unsigned char *st = catamap_map_u8(&m, "status");
 *   float x, y; int s = catamap_map_ground(&m, u, v, &x, &y);
 *   catamap_map_free(&m);
 *
 * Values are little-endian IEEE float32; this reader assumes a
 * little-endian host (every robot CPU in use) and checks it at run time.
 */
#ifndef CATAMAP_MAP_H
#define CATAMAP_MAP_H

#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifdef __cplusplus
extern "C" {
#endif

enum {
    CATAMAP_OK = 0,
    CATAMAP_ERR_OPEN = 1,     /* file cannot be opened or read */
    CATAMAP_ERR_FORMAT = 2,   /* bad magic, version or truncated */
    CATAMAP_ERR_MEMORY = 3,
    CATAMAP_ERR_ENDIAN = 4    /* big-endian host */
};

enum { CATAMAP_TYPE_F32 = 1, CATAMAP_TYPE_U8 = 2 };
enum { CATAMAP_STATUS_VALID = 0, CATAMAP_STATUS_MISS = 1, CATAMAP_STATUS_HORIZON = 2,
       CATAMAP_STATUS_MASKED = 3, CATAMAP_STATUS_RANGE = 4 };

#define CATAMAP_MAX_FIELDS 16

typedef struct {
    char name[25];
    uint32_t type;
    const void *data;
} catamap_field;

typedef struct {
    uint32_t width, height, version, field_count;
    const char *calibration_yaml;   /* NUL-terminated copy */
    catamap_field fields[CATAMAP_MAX_FIELDS];
    unsigned char *buffer_;         /* the whole file */
    char *yaml_;
} catamap_map;

static inline uint32_t catamap_rd32_(const unsigned char *p) {
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

static inline uint64_t catamap_rd64_(const unsigned char *p) {
    return (uint64_t)catamap_rd32_(p) | ((uint64_t)catamap_rd32_(p + 4) << 32);
}

static inline void catamap_map_free(catamap_map *m) {
    if (!m) return;
    free(m->buffer_);
    free(m->yaml_);
    memset(m, 0, sizeof(*m));
}

static inline int catamap_map_load(const char *path, catamap_map *m) {
    const uint16_t one = 1;
    FILE *f;
    long size = -1;
    unsigned char *b;
    uint32_t n, L, i;
    size_t off;
    memset(m, 0, sizeof(*m));
    if (*(const unsigned char *)&one != 1) return CATAMAP_ERR_ENDIAN;
    f = fopen(path, "rb");
    if (!f) return CATAMAP_ERR_OPEN;
    if (fseek(f, 0, SEEK_END) != 0 || (size = ftell(f)) < 0 || fseek(f, 0, SEEK_SET) != 0) {
        fclose(f);
        return CATAMAP_ERR_OPEN;
    }
    if (size < 24) {
        fclose(f);
        return CATAMAP_ERR_FORMAT;
    }
    b = (unsigned char *)malloc((size_t)size);
    if (!b) { fclose(f); return CATAMAP_ERR_MEMORY; }
    if (fread(b, 1, (size_t)size, f) != (size_t)size) { fclose(f); free(b); return CATAMAP_ERR_OPEN; }
    fclose(f);
    m->buffer_ = b;
    if (memcmp(b, "CATAMAP\0", 8) != 0) { catamap_map_free(m); return CATAMAP_ERR_FORMAT; }
    m->version = (uint32_t)b[8] | ((uint32_t)b[9] << 8);
    n = (uint32_t)b[10] | ((uint32_t)b[11] << 8);
    m->width = catamap_rd32_(b + 12);
    m->height = catamap_rd32_(b + 16);
    L = catamap_rd32_(b + 20);
    if (m->version != 1 || n > CATAMAP_MAX_FIELDS) { catamap_map_free(m); return CATAMAP_ERR_FORMAT; }
    off = 24;
    if (off + 40u * n + L > (size_t)size) { catamap_map_free(m); return CATAMAP_ERR_FORMAT; }
    for (i = 0; i < n; ++i, off += 40) {
        catamap_field *fd = &m->fields[i];
        uint64_t pos = catamap_rd64_(b + off + 32);
        uint64_t item;
        memcpy(fd->name, b + off, 24);
        fd->name[24] = '\0';
        fd->type = catamap_rd32_(b + off + 24);
        item = fd->type == CATAMAP_TYPE_F32 ? 4u : fd->type == CATAMAP_TYPE_U8 ? 1u : 0u;
        /* each bound alone, so that no product or sum can wrap around */
        if (item == 0 || pos % item != 0 || pos > (uint64_t)size || m->width == 0 ||
            m->height > ((uint64_t)size - pos) / item / m->width) {
            catamap_map_free(m);
            return CATAMAP_ERR_FORMAT;
        }
        fd->data = b + pos;
    }
    m->field_count = n;
    m->yaml_ = (char *)malloc(L + 1);
    if (!m->yaml_) { catamap_map_free(m); return CATAMAP_ERR_MEMORY; }
    memcpy(m->yaml_, b + off, L);
    m->yaml_[L] = '\0';
    m->calibration_yaml = m->yaml_;
    return CATAMAP_OK;
}

static inline const catamap_field *catamap_map_field(const catamap_map *m, const char *name) {
    uint32_t i;
    for (i = 0; i < m->field_count; ++i)
        if (strcmp(m->fields[i].name, name) == 0) return &m->fields[i];
    return NULL;
}

/* The H x W float32 array of a field, or NULL if absent or not float32. */
static inline const float *catamap_map_f32(const catamap_map *m, const char *name) {
    const catamap_field *f = catamap_map_field(m, name);
    return f && f->type == CATAMAP_TYPE_F32 ? (const float *)f->data : NULL;
}

static inline const unsigned char *catamap_map_u8(const catamap_map *m, const char *name) {
    const catamap_field *f = catamap_map_field(m, name);
    return f && f->type == CATAMAP_TYPE_U8 ? (const unsigned char *)f->data : NULL;
}

/* Ground point (robot frame, mm) of pixel (u, v); returns its status code,
 * or -1 for a pixel outside the image. */
static inline int catamap_map_ground(const catamap_map *m, uint32_t u, uint32_t v, float *x_mm, float *y_mm) {
    const float *xs = catamap_map_f32(m, "x_mm"), *ys = catamap_map_f32(m, "y_mm");
    const unsigned char *st = catamap_map_u8(m, "status");
    size_t k;
    if (u >= m->width || v >= m->height || !xs || !ys || !st) return -1;
    k = (size_t)v * m->width + u;
    *x_mm = xs[k];
    *y_mm = ys[k];
    return st[k];
}

#ifdef __cplusplus
}
#endif
#endif /* CATAMAP_MAP_H */
