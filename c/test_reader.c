/* Reads a catamap binary map and prints, for each (u, v) given on the
 * command line, "u v status x_mm y_mm r_mm resolution" (one line each), so
 * that the Python test suite can check the C reader against Python. */
#include "catamap_map.h"

int main(int argc, char **argv) {
    catamap_map m;
    int rc, i;
    const float *r, *res;
    if (argc < 2) {
        fprintf(stderr, "usage: %s MAP.bin [U V]...\n", argv[0]);
        return 2;
    }
    rc = catamap_map_load(argv[1], &m);
    if (rc != CATAMAP_OK) {
        printf("error %d\n", rc);
        return 1;
    }
    r = catamap_map_f32(&m, "r_mm");
    res = catamap_map_f32(&m, "resolution_mm_per_px");
    if (!r || !res) {
        printf("error fields\n");
        catamap_map_free(&m);
        return 1;
    }
    printf("size %u %u fields %u yaml %d\n", m.width, m.height, m.field_count,
           strstr(m.calibration_yaml, "catamap: 1") != NULL);
    for (i = 2; i + 1 < argc; i += 2) {
        unsigned u = (unsigned)atoi(argv[i]), v = (unsigned)atoi(argv[i + 1]);
        float x = 0, y = 0;
        int s = catamap_map_ground(&m, u, v, &x, &y);
        size_t k = (size_t)v * m.width + u;
        if (s < 0) {
            printf("%u %u -1\n", u, v);
            continue;
        }
        printf("%u %u %d %.9g %.9g %.9g %.9g\n", u, v, s, x, y, r[k], res[k]);
    }
    catamap_map_free(&m);
    return 0;
}
