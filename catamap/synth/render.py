"""Synthetic camera images with complete ground truth.

:func:`render` produces the image a robot's omnidirectional camera would
deliver for a calibration and a :class:`~catamap.scene.Scene`, and the truth
that goes with it.  Every part of the picture is placed in 3-D and reached
through the one tracer (:mod:`catamap.trace`): for each sample of a pixel,
``mirror_rays_from_pixel`` gives the mirror hit point H and the reflected
unit direction D (camera frame); the renderer intersects that ray with the
scene, nearest first:

* camera side (pinhole -> H, the lens ray): the three vertical posts that
  hold the mirror (cylinders along the camera's +Y) -> dark radial sectors;
  pixels whose lens ray misses the mirror see only the dark mount ring;
* the camera's lens body: a white cylinder about the lens axis, top just
  above the pinhole (seen in the mirror's centre);
* the robot's own top: the plane z = top height (robot frame) inside the
  outline (a circle with a flat front or a notch);
* the goals as 3-D objects (posts, crossbar, net strands), in the field frame;
* the surroundings: walls (people and furniture as seeded noisy texture), the
  floor beyond the carpet's border, the ceiling;
* the ground plane z = 0: the green carpet with slow texture and the white
  lines (:meth:`Field.distance_to_lines`, exact) and marks.

Samples are averaged (``supersample`` per pixel on a k x k grid) in linear
light, then the camera acts: vignetting, exposure and white balance, defocus
blur (a blur disc that grows with |1/g - 1/focus|, g the pinhole-to-mirror
distance), sensor noise (read + shot), sRGB encoding and optional JPEG.
Everything random comes from the scene's seed: the same seed gives the same
image bit for bit.
"""

from __future__ import annotations

import math
from pathlib import Path

import numba as nb
import numpy as np

from catamap.maps import analysis
from catamap.maps.distance_map import compute_map
from catamap.model import calibration as calib_mod
from catamap.model import project, trace
from catamap.model.presets import knocked_preset
from catamap.synth.field import Field, load_field, robot_from_field
from catamap.synth.scene import PRESETS, Scene, SceneError, load_scene
from catamap.util.fileio import InputError, write_with
from catamap.util.jit import jit, pjit

__all__ = ["render", "load_scene", "Scene", "save_truth", "load_truth", "resolve_calibration", "scene_calibration",
           "LABELS", "plate_calibration", "PRESETS"]

# Per-sample labels (truth["labels"], pixel centres).
GROUND, MOUNT, LENS, BODY, POST, GOAL, SURROUNDINGS = range(7)
LABELS = {GROUND: "carpet (field and border)", MOUNT: "mount ring beyond the mirror rim",
          LENS: "lens body", BODY: "robot top", POST: "mirror post", GOAL: "goal",
          SURROUNDINGS: "floor, walls, ceiling beyond the carpet"}
MASKED_LABELS = (MOUNT, LENS, BODY, POST)

MIRROR_REFLECTANCE = 0.9
TOP_BELOW_PINHOLE_MM = 250.0  # default robot top: this far below the camera's pinhole
_GAMMA = 2.2


def resolve_calibration(name_or_calib) -> calib_mod.Calibration:
    """A Calibration, the words ``reference`` / ``knocked``, or a YAML path."""
    if isinstance(name_or_calib, calib_mod.Calibration):
        return name_or_calib
    s = str(name_or_calib)
    if s == "reference":
        return calib_mod.reference()
    if s == "knocked":
        return knocked_preset()
    return calib_mod.load(s)


def scene_calibration(scene: Scene) -> calib_mod.Calibration:
    """The calibration a scene names (``reference``, ``knocked``, or a path
    relative to the scene file); the reference robot when it names none."""
    name = scene.calibration
    if name is None or name in ("reference", "knocked"):
        return resolve_calibration(name or "reference")
    path = Path(name)
    if not path.is_absolute() and not scene.source.startswith("<"):
        path = Path(scene.source).parent / path
    return resolve_calibration(path)


def plate_calibration(calib, height_mm: float) -> calib_mod.Calibration:
    """The calibration whose "ground" is the plane ``height_mm`` above the
    real ground (parallel to it), with the same robot axes and a robot
    origin straight above the real one: its ``ground_from_pixel`` and
    ``pixel_from_ground`` trace onto that plane (used for the robot's top).

    With n the ground normal (camera frame), ex, ey the robot axes:
    hmf' = hmf - h / n_y and (ox', oy') = (ox, oy) - h (ex_y, ey_y) / n_y.
    """
    R, _ = trace.robot_from_camera(calib)
    ex, ey, n = R
    h = float(height_mm)
    ox, oy = calib.robot.center_offset_mm
    return calib.with_values({
        "ground.mirror_height_mm": calib.ground.mirror_height_mm - h / n[1],
        "robot.center_offset_mm": [ox - h * ex[1] / n[1], oy - h * ey[1] / n[1]],
    })


def _lin(rgb) -> np.ndarray:
    return (np.asarray(rgb, np.float64) / 255.0) ** _GAMMA


def _image_angle(du, dv):
    """Image-angle convention: degrees counter-clockwise from +u, v down."""
    return np.degrees(np.arctan2(-np.asarray(dv, float), np.asarray(du, float))) % 360.0


class _Noise:
    """Seeded value noise: smooth random fields on a 256 x 256 lattice."""

    def __init__(self, rng: np.random.Generator, layers: int = 8):
        self.tab = rng.uniform(-1.0, 1.0, size=(layers, 256, 256))

    def __call__(self, x, y, cell, layer=0):
        """Smooth noise in [-1, 1] at points (x, y), lattice spacing ``cell``."""
        x, y = np.broadcast_arrays(np.asarray(x, np.float64), np.asarray(y, np.float64))
        out = np.empty(x.size)
        _value_noise_kernel(np.ascontiguousarray(x).ravel(), np.ascontiguousarray(y).ravel(),
                            1.0 / cell, self.tab[layer], out)
        return out.reshape(x.shape)


    def octaves(self, x, y, cells, weights, layers):
        """A weighted sum of noise fields (one pass over the points)."""
        x, y = np.broadcast_arrays(np.asarray(x, np.float64), np.asarray(y, np.float64))
        out = np.zeros(x.size)
        _octaves_kernel(np.ascontiguousarray(x).ravel(), np.ascontiguousarray(y).ravel(),
                        1.0 / np.asarray(cells, np.float64), np.asarray(weights, np.float64),
                        np.ascontiguousarray(self.tab[list(layers)]), out)
        return out.reshape(x.shape)


@jit(inline="always")
def _noise_at(x, y, inv_cell, tab):
    fx = x * inv_cell
    fy = y * inv_cell
    ix = math.floor(fx)
    iy = math.floor(fy)
    tx = fx - ix
    ty = fy - iy
    tx = tx * tx * (3.0 - 2.0 * tx)
    ty = ty * ty * (3.0 - 2.0 * ty)
    i0 = int(ix) & 255
    j0 = int(iy) & 255
    i1 = (i0 + 1) & 255
    j1 = (j0 + 1) & 255
    a = tab[j0, i0] + (tab[j0, i1] - tab[j0, i0]) * tx
    b = tab[j1, i0] + (tab[j1, i1] - tab[j1, i0]) * tx
    return a + (b - a) * ty


@pjit
def _octaves_kernel(x, y, inv_cells, weights, tabs, out):
    for i in nb.prange(x.size):
        acc = 0.0
        for k in range(inv_cells.size):
            acc += weights[k] * _noise_at(x[i], y[i], inv_cells[k], tabs[k])
        out[i] = acc


def _value_noise_loop(x, y, inv_cell, tab, out):
    for i in nb.prange(x.size):
        out[i] = _noise_at(x[i], y[i], inv_cell, tab)


# parallel for big arrays; serial for small ones (thread start-up dominates
# there, badly so on a loaded machine)
_value_noise_par = pjit(_value_noise_loop)
_value_noise_ser = jit(_value_noise_loop)


def _value_noise_kernel(x, y, inv_cell, tab, out):
    (_value_noise_par if x.size > 200_000 else _value_noise_ser)(x, y, inv_cell, tab, out)


class _World:
    """A scene placed for one calibration: every object in its own frame."""

    def __init__(self, calib, scene: Scene, field: Field):
        self.calib, self.scene, self.field = calib, scene, field
        self.R, self.O = trace.robot_from_camera(calib)
        self.pinhole_height = float(-(self.R @ self.O)[2])
        rob = scene.robot
        self.top_h = rob["top_height_mm"] if rob["top_height_mm"] is not None else self.pinhole_height - TOP_BELOW_PINHOLE_MM
        if not 0 < self.top_h < self.pinhole_height - 5.0:
            raise SceneError(scene.source, "robot.top_height_mm",
                             f"expected a height above 0 and below the camera's pinhole "
                             f"({self.pinhole_height:.1f} mm above the ground for {calib.source}), got {self.top_h:.1f}")
        self.pose = scene.pose_rad()
        mir = calib.mirror
        self.profile = calib.profile()
        p = scene.posts
        mcx, mcz = mir.axis_offset_mm
        a = np.radians(p["angles_deg"])
        # robot frame angle a (from the front, +x = camera +Z, +y = camera +X)
        self.post_c = np.c_[mcx + p["distance_mm"] * np.sin(a), mcz + p["distance_mm"] * np.cos(a)]
        self.post_r = 0.5 * p["width_mm"]
        self.post_bottom = p["bottom_mm"]
        self.post_top = mir.apex_height_mm + float(self.profile.sag(p["distance_mm"]))
        if p["distance_mm"] + self.post_r > mir.rim_radius_mm:
            raise SceneError(scene.source, "posts.distance_mm",
                             f"expected the posts inside the mirror rim ({mir.rim_radius_mm} mm), "
                             f"got distance {p['distance_mm']} + half width {self.post_r}")
        rng = np.random.default_rng([scene.seed, 0])
        self.noise = _Noise(rng)
        self._goals()
        self._surroundings(rng)

    # -- scene parts -------------------------------------------------------
    def _goals(self):
        """Axis-aligned boxes (frame) and net rectangles, field frame."""
        boxes, nets = [], []
        for g in self.field.goals:
            s, xg, yc = g["direction"], g["x_mm"], g["y_mm"]
            w, hgt, dp, p = g["width_mm"], g["height_mm"], g["depth_mm"], g["post_mm"]
            xa, xb = sorted((xg, xg + s * p))
            for side in (-1, 1):
                y0, y1 = sorted((yc + side * 0.5 * w, yc + side * (0.5 * w + p)))
                boxes.append((xa, xb, y0, y1, 0.0, hgt + p))
            boxes.append((xa, xb, yc - 0.5 * w - p, yc + 0.5 * w + p, hgt, hgt + p))
            xback = xg + s * dp
            x0, x1 = sorted((xg + s * p, xback))
            yl, yr = yc - 0.5 * w - 0.5 * p, yc + 0.5 * w + 0.5 * p
            nets.append((0, xback, yl, yr, 0.0, hgt))     # back: plane x = xback
            nets.append((1, yl, x0, x1, 0.0, hgt))        # sides: plane y = const
            nets.append((1, yr, x0, x1, 0.0, hgt))
            nets.append((2, hgt, x0, x1, yl, yr))          # roof: plane z = hgt
        self.boxes = np.array(boxes, np.float64).reshape(-1, 6)
        self.nets_arr = np.array(nets, np.float64).reshape(-1, 6)

    def _surroundings(self, rng):
        f, s = self.field, self.scene.surroundings
        hx, hy = f.outer_half_extent()
        self.carpet_half = (hx, hy)
        self.wall_half = (hx + s["wall_gap_mm"], hy + s["wall_gap_mm"])
        self.wall_h = s["wall_height_mm"]
        perim = 4 * (self.wall_half[0] + self.wall_half[1])
        self.perimeter = perim
        # furniture: (s0, s1, z1, rgb linear); people: (s centre, shirt, trousers)
        fur = []
        for _ in range(s["furniture"]):
            s0 = rng.uniform(0, perim)
            fur.append((s0, s0 + rng.uniform(400, 1600), rng.uniform(500, 1900),
                        _lin(rng.uniform(25, 150, 3) * np.array([1.0, 0.9, 0.8]))))
        ppl = []
        for _ in range(s["people"]):
            ppl.append((rng.uniform(0, perim), _lin(rng.uniform(20, 230, 3)), _lin(rng.uniform(15, 90, 3)),
                        rng.uniform(0.85, 1.1)))
        lamps = rng.uniform(-1, 1, size=(8, 2)) * np.array(self.wall_half)
        self.furniture, self.people, self.lamps = fur, ppl, lamps

    # -- shading -------------------------------------------------------------
    def shade(self, u, v, want_rgb: bool = True):
        """Linear RGB (n, 3), label (n,) and pinhole-to-mirror distance
        (n,) (NaN off the mirror) of samples at flat sub-pixel arrays u, v."""
        calib, sc = self.calib, self.scene
        u = np.ascontiguousarray(u, np.float64).ravel()
        v = np.ascontiguousarray(v, np.float64).ravel()
        n = u.size
        st, hit, dirc = trace.mirror_rays_from_pixel(calib, u, v)
        # camera side: the lens ray from the pinhole up to the mirror hit
        lens_dir = trace.camera_rays_from_pixel(calib, u, v)
        label = np.empty(n, np.uint8)
        dist = np.empty(n)
        _camera_side_kernel(st, hit, lens_dir, self.post_c, self.post_r, self.post_bottom, self.post_top,
                            label, dist)
        blocked = label == POST
        ray = label == 255
        label[ray] = GROUND  # replaced below by the world side
        rgb = np.zeros((n, 3)) if want_rgb else None
        if want_rgb:
            m = label == MOUNT
            if m.any():
                rgb[m] = _lin(sc.mount_rgb) * (1 + 0.15 * self.noise(u[m], v[m], 6.0, 7))[:, None]
            rgb[blocked] = _lin(sc.posts["rgb"]) * (1 + 0.1 * self.noise(u[blocked], v[blocked], 3.0, 7))[:, None]
        idx = np.nonzero(ray)[0]
        if idx.size:
            lab, col = self._world_side(hit[idx], dirc[idx], want_rgb)
            label[idx] = lab
            if want_rgb:
                rgb[idx] = col * MIRROR_REFLECTANCE
        return rgb, label, dist

    def _world_side(self, H, D, want_rgb):
        """Nearest object along reflected rays (camera-frame H, D): label and colour."""
        sc = self.scene
        n = H.shape[0]
        r = sc.robot
        half = 0.5 * r["front_size_mm"]
        R = r["radius_mm"]
        cut = math.sqrt(R * R - half * half) if r["front"] == "flat" else R - r["notch_depth_mm"]
        params = np.array([sc.lens["radius_mm"], sc.lens["top_mm"], self.top_h, R, half, cut,
                           1.0 if r["front"] == "flat" else 0.0, *self.pose, *self.wall_half, self.wall_h])
        k = np.empty(n, np.int64)
        t_sel = np.empty(n)
        P = np.empty((n, 3))
        plate_xy = np.empty((n, 2))
        is_net = np.empty(n, np.bool_)
        on_wall = np.empty(n, np.bool_)
        _intersect_kernel(np.ascontiguousarray(H), np.ascontiguousarray(D), self.R, self.O, params,
                          self.boxes, self.nets_arr, k, t_sel, P, plate_xy, is_net, on_wall)
        label = np.array([LENS, BODY, GOAL, GROUND, SURROUNDINGS], np.uint8)[k]
        xp, yp = plate_xy[:, 0], plate_xy[:, 1]
        # the ground beyond the carpet is floor, not carpet
        g = k == 3
        off_carpet = g & ((np.abs(P[:, 0]) > self.carpet_half[0]) | (np.abs(P[:, 1]) > self.carpet_half[1]))
        label[off_carpet] = SURROUNDINGS
        if not want_rgb:
            return label, None
        rgb = np.zeros((n, 3))
        m = k == 0
        rgb[m] = _lin(sc.lens["rgb"]) * (0.92 + 0.05 * self.noise(P[m, 0], P[m, 2], 4.0, 6))[:, None]
        m = k == 1
        rgb[m] = _lin(sc.robot["rgb"]) * (1 + 0.2 * self.noise(xp[m], yp[m], 40.0, 6))[:, None]
        m = k == 2
        if m.any():
            base = np.where(is_net[m][:, None], _lin([190, 190, 195]), _lin([240, 240, 240]))
            rgb[m] = base * (1 + 0.05 * self.noise(P[m, 0] + P[m, 1], P[m, 2], 30.0, 5))[:, None]
        m = g & ~off_carpet
        if m.any():
            rgb[m] = self._carpet(P[m, 0], P[m, 1])
        m = off_carpet
        if m.any():
            fl = _lin(sc.surroundings["floor_rgb"])
            nz = 0.25 * self.noise(P[m, 0], P[m, 1], 700.0, 4) + 0.1 * self.noise(P[m, 0], P[m, 1], 40.0, 4)
            rgb[m] = fl * (1 + nz)[:, None]
        m = k == 4
        if m.any():
            rgb[m] = self._room(P[m], on_wall[m])
        return label, rgb

    def inside_outline(self, x, y):
        """Whether robot-frame points (mm) lie inside the robot's top outline."""
        r = self.scene.robot
        R = r["radius_mm"]
        inside = x * x + y * y <= R * R
        half = 0.5 * r["front_size_mm"]
        if r["front"] == "flat":
            inside &= x <= math.sqrt(R * R - half * half)
        else:
            inside &= ~((x > R - r["notch_depth_mm"]) & (np.abs(y) < half))
        return inside

    def outline_points(self, n: int = 720) -> np.ndarray:
        """Robot-frame points (n, 2) on the top's outline (for the truth)."""
        a = np.linspace(-np.pi, np.pi, n, endpoint=False)
        R = self.scene.robot["radius_mm"]
        rr = np.full(n, R)
        x, y = rr * np.cos(a), rr * np.sin(a)
        r = self.scene.robot
        half = 0.5 * r["front_size_mm"]
        if r["front"] == "flat":
            xf = math.sqrt(R * R - half * half)
            cut = x > xf
            x[cut] = xf
        else:
            cut = (x > R - r["notch_depth_mm"]) & (np.abs(y) < half)
            x[cut] = R - r["notch_depth_mm"]
        return np.c_[x, y]

    def _carpet(self, X, Y):
        sc, f = self.scene, self.field
        tex = sc.carpet["texture"]
        nz = self.noise.octaves(X, Y, (1800.0, 330.0, 18.0), (0.6, 0.3, 0.35), (0, 1, 2))
        rgb = _lin(sc.carpet["rgb"])[None, :] * (1 + tex * nz)[:, None]
        on_line = f.covered(X, Y)
        if on_line.any():
            ln = _lin(sc.carpet["line_rgb"]) * (1 + 0.4 * tex * nz[on_line])[:, None]
            rgb[on_line] = ln
        return rgb

    def _room(self, P, on_wall):
        """Walls (people, furniture: seeded noisy texture) and the ceiling."""
        sc = self.scene.surroundings
        n = P.shape[0]
        wx, wy = self.wall_half
        X, Y, Z = P[:, 0], P[:, 1], P[:, 2]
        # perimeter coordinate, counter-clockwise from the (+x, -y) corner
        s = np.where(np.abs(np.abs(X) - wx) < np.abs(np.abs(Y) - wy),
                     np.where(X > 0, Y + wy, 2 * wy + 2 * wx + (wy - Y)),
                     np.where(Y > 0, 2 * wy + (wx - X), 4 * wy + 2 * wx + (X + wx)))
        n_big, n_fine, n_mid = (self.noise(s, Z, 900.0, 3), self.noise(s, Z, 45.0, 4),
                                self.noise(s, Z, 160.0, 5))
        # clutter: colour blotches at two scales, so the far field is busy like a real lab's
        chroma = np.stack([self.noise(s + 7e4 * c, Z, 350.0, 6) for c in range(3)], axis=1)
        wall = _lin(sc["wall_rgb"])[None, :] * (1 + 0.25 * n_big + 0.12 * n_fine + 0.08 * n_mid)[:, None]
        wall *= 1 + 0.35 * chroma
        wall[Z < 950] *= 0.75
        for s0, s1, z1, col in self.furniture:
            m = (s >= s0) & (s <= s1) & (Z <= z1)
            if m.any():
                shelf = np.where(np.mod(Z[m], 380.0) < 40.0, 0.5, 1.0)   # shelves, table edges
                wall[m] = col * (shelf * (1 + 0.35 * n_mid[m] + 0.2 * n_fine[m]))[:, None]
        for sp, shirt, trousers, k in self.people:
            ds = np.abs(s - sp)
            near = ds < 230 * k
            if not near.any():
                continue
            legs = near & (ds < 170 * k) & (Z < 850 * k)
            torso = near & (Z >= 850 * k) & (Z < 1450 * k)
            head = near & (((ds / (110 * k)) ** 2 + ((Z - 1570 * k) / (130 * k)) ** 2) < 1)
            wall[legs] = trousers * (1 + 0.1 * n_fine[legs])[:, None]
            wall[torso] = shirt * (1 + 0.2 * n_mid[torso])[:, None]
            wall[head] = _lin([190, 150, 120])
        ceil = _lin(sc["ceiling_rgb"])[None, :] * (1 + 0.05 * self.noise(X, Y, 500.0, 3))[:, None]
        for lx, ly in self.lamps:
            lamp = (np.abs(X - lx) < 600) & (np.abs(Y - ly) < 150)
            ceil[lamp] = 1.6
        out = np.where(on_wall[:, None], wall, ceil)
        return np.clip(out, 0.0, 2.0)[:n]


@pjit
def _camera_side_kernel(st, hit, lens_dir, post_c, post_r, bottom, post_top, label, dist):
    """Camera side of each sample: the lens ray from the pinhole runs up to
    the mirror hit (or, off the mirror, up to the posts' tops).  label: POST
    where it passes through a vertical post (a cylinder along +Y from
    ``bottom`` up), MOUNT off the mirror, 255 to continue to the world side;
    dist: pinhole-to-mirror distance (NaN off the mirror)."""
    for i in nb.prange(st.shape[0]):
        if st[i] == 0:
            hx, hy, hz = hit[i, 0], hit[i, 1], hit[i, 2]
            tend = math.sqrt(hx * hx + hy * hy + hz * hz)
            lx, ly, lz = hx / tend, hy / tend, hz / tend
            ytop = np.inf
            dist[i] = tend
        else:
            lx, ly, lz = lens_dir[i, 0], lens_dir[i, 1], lens_dir[i, 2]
            tend = np.inf
            ytop = post_top
            dist[i] = np.nan
        blocked = False
        a = lx * lx + lz * lz
        if ly > 0.0 and a > 0.0:
            tb = bottom / ly
            tt = min(ytop / ly, tend)
            for j in range(post_c.shape[0]):
                cx, cz = post_c[j, 0], post_c[j, 1]
                b = -2.0 * (lx * cx + lz * cz)
                c = cx * cx + cz * cz - post_r * post_r
                disc = b * b - 4.0 * a * c
                if disc < 0.0:
                    continue
                sq = math.sqrt(disc)
                lo = max((-b - sq) / (2.0 * a), tb, 0.0)
                hi = min((-b + sq) / (2.0 * a), tt)
                if lo < hi:
                    blocked = True
                    break
        if blocked:
            label[i] = POST
        elif st[i] == 0:
            label[i] = 255
        else:
            label[i] = MOUNT


_MESH_MM, _STRAND_MM = 100.0, 14.0  # goal net: mesh pitch and strand width


@jit
def _box_entry(hx, hy, hz, dx, dy, dz, b):
    """Entry distance of a ray into the axis-aligned box b = (x0, x1, y0, y1, z0, z1); inf if missed."""
    lo, hi = 0.0, np.inf
    for ax in range(3):
        o = hx if ax == 0 else (hy if ax == 1 else hz)
        d = dx if ax == 0 else (dy if ax == 1 else dz)
        if d == 0.0:
            if o < b[2 * ax] or o > b[2 * ax + 1]:
                return np.inf
            continue
        a = (b[2 * ax] - o) / d
        c = (b[2 * ax + 1] - o) / d
        if a > c:
            a, c = c, a
        lo = max(lo, a)
        hi = min(hi, c)
    return lo if lo <= hi else np.inf


@pjit
def _intersect_kernel(H, D, R, O, prm, boxes, nets, k, t_out, P, plate_xy, is_net, on_wall):
    """Nearest scene object along each reflected ray (not a tracer: the rays
    come from trace.mirror_rays_from_pixel).  k: 0 lens, 1 robot top, 2 goal,
    3 ground, 4 room (walls, ceiling).  P: the hit point, field frame."""
    rl, ltop, top_h, Rb, half, cut, flat = prm[0], prm[1], prm[2], prm[3], prm[4], prm[5], prm[6]
    px0, py0, hd, wx, wy, wh = prm[7], prm[8], prm[9], prm[10], prm[11], prm[12]
    ch, sh = math.cos(hd), math.sin(hd)
    for i in nb.prange(H.shape[0]):
        hx, hy, hz = H[i, 0], H[i, 1], H[i, 2]
        dx, dy, dz = D[i, 0], D[i, 1], D[i, 2]
        best, kind = np.inf, 4
        # lens body: cylinder about the camera's +Y axis, cap at y = ltop
        if dy < 0.0:
            t = (ltop - hy) / dy
            x, z = hx + t * dx, hz + t * dz
            if t > 0.0 and x * x + z * z <= rl * rl:
                best, kind = t, 0
        a = dx * dx + dz * dz
        c = hx * hx + hz * hz - rl * rl
        if a > 0.0 and c > 0.0:
            b = 2.0 * (hx * dx + hz * dz)
            disc = b * b - 4.0 * a * c
            if disc >= 0.0:
                t = (-b - math.sqrt(disc)) / (2.0 * a)
                if t > 0.0 and hy + t * dy <= ltop and t < best:
                    best, kind = t, 0
        # robot frame
        qx, qy, qz = hx - O[0], hy - O[1], hz - O[2]
        rx = R[0, 0] * qx + R[0, 1] * qy + R[0, 2] * qz
        ry = R[1, 0] * qx + R[1, 1] * qy + R[1, 2] * qz
        rz = R[2, 0] * qx + R[2, 1] * qy + R[2, 2] * qz
        ex = R[0, 0] * dx + R[0, 1] * dy + R[0, 2] * dz
        ey = R[1, 0] * dx + R[1, 1] * dy + R[1, 2] * dz
        ez = R[2, 0] * dx + R[2, 1] * dy + R[2, 2] * dz
        plate_xy[i, 0] = np.nan
        plate_xy[i, 1] = np.nan
        t_ground = np.inf
        if ez < 0.0:
            t = (top_h - rz) / ez
            xp, yp = rx + t * ex, ry + t * ey
            plate_xy[i, 0] = xp
            plate_xy[i, 1] = yp
            inside = xp * xp + yp * yp <= Rb * Rb
            if flat > 0.5:
                inside = inside and xp <= cut
            else:
                inside = inside and not (xp > cut and abs(yp) < half)
            if t > 0.0 and inside and t < best:
                best, kind = t, 1
            t_ground = -rz / ez
        # field frame
        fx, fy, fz = px0 + ch * rx - sh * ry, py0 + sh * rx + ch * ry, rz
        gx, gy, gz = ch * ex - sh * ey, sh * ex + ch * ey, ez
        net = False
        for j in range(boxes.shape[0]):
            t = _box_entry(fx, fy, fz, gx, gy, gz, boxes[j])
            if t < best:
                best, kind, net = t, 2, False
        for j in range(nets.shape[0]):
            ax = int(nets[j, 0])
            o = fx if ax == 0 else (fy if ax == 1 else fz)
            d = gx if ax == 0 else (gy if ax == 1 else gz)
            if d == 0.0:
                continue
            t = (nets[j, 1] - o) / d
            if not (0.0 < t < best):
                continue
            if ax == 0:
                pa, pb = fy + t * gy, fz + t * gz
            elif ax == 1:
                pa, pb = fx + t * gx, fz + t * gz
            else:
                pa, pb = fx + t * gx, fy + t * gy
            if nets[j, 2] <= pa <= nets[j, 3] and nets[j, 4] <= pb <= nets[j, 5]:
                if pa % _MESH_MM < _STRAND_MM or pb % _MESH_MM < _STRAND_MM:
                    best, kind, net = t, 2, True
        # the room: the wall box's exit, the ceiling
        tx = ((wx if gx > 0 else -wx) - fx) / gx if gx != 0.0 else np.inf
        ty = ((wy if gy > 0 else -wy) - fy) / gy if gy != 0.0 else np.inf
        t_wall = min(abs(tx), abs(ty))
        t_ceil = (wh - fz) / gz if gz > 0.0 else np.inf
        t_room = min(t_wall, t_ceil)
        if t_ground < best and t_ground <= t_room:
            best, kind = t_ground, 3
        elif t_room < best:
            best, kind = t_room, 4
        k[i] = kind
        t_out[i] = best
        is_net[i] = net
        on_wall[i] = t_wall <= t_ceil
        P[i, 0] = fx + best * gx
        P[i, 1] = fy + best * gy
        P[i, 2] = fz + best * gz


def _sample_offsets(k: int) -> np.ndarray:
    g = (np.arange(k) + 0.5) / k - 0.5
    du, dv = np.meshgrid(g, g)
    return np.c_[du.ravel(), dv.ravel()]


def _camera(calib, scene: Scene, lin: np.ndarray, dist: np.ndarray, noise_scale: float) -> np.ndarray:
    """Linear scene radiance (H, W, 3) -> the delivered uint8 RGB image."""
    import cv2

    H, W = lin.shape[:2]
    vv, uu = np.mgrid[0:H, 0:W]
    rc = math.hypot(0.5 * (W - 1), 0.5 * (H - 1))
    r2 = ((uu - 0.5 * (W - 1)) ** 2 + (vv - 0.5 * (H - 1)) ** 2) / (rc * rc)
    vign = 1.0 - scene.vignetting * r2
    gain = scene.lighting["exposure"] * np.asarray(scene.lighting["white_balance"])
    img = (lin * vign[..., None] * gain).astype(np.float32)
    # defocus: blur-disc diameter on the sensor A f |1/g - 1/g_focus|, g the
    # distance to the mirror; the disc's radius taken as 2 sigma
    A, gf = scene.blur["aperture_mm"], scene.blur["focus_mm"]
    if A > 0 or scene.blur["base_px"] > 0:
        g = np.where(np.isfinite(dist), dist, np.nanmax(dist) if np.isfinite(dist).any() else gf)
        f = calib.camera.focal_mm
        sigma = A * f * np.abs(1.0 / g - 1.0 / gf) / calib.camera.pixel_pitch_mm[0] / 4.0
        sigma = np.hypot(sigma, scene.blur["base_px"])   # plus the lens's own softness
        levels = [0.0, 0.4, 0.7, 1.0, 1.5, 2.2, 3.2, 4.5]
        sigma = np.clip(sigma, 0, levels[-1])
        blurred = [img if s == 0 else cv2.GaussianBlur(img, (0, 0), s, borderType=cv2.BORDER_REFLECT)
                   for s in levels]
        out = np.zeros_like(img)
        for i in range(len(levels) - 1):
            s0, s1 = levels[i], levels[i + 1]
            m = (sigma >= s0) & (sigma <= s1) if i == 0 else (sigma > s0) & (sigma <= s1)
            if m.any():
                w = ((sigma[m] - s0) / (s1 - s0))[:, None]
                out[m] = blurred[i][m] * (1 - w) + blurred[i + 1][m] * w
        img = out
    enc = 255.0 * np.clip(img, 0, 1) ** (1.0 / _GAMMA)
    rng = np.random.default_rng([scene.seed, 1])
    nz = scene.noise
    sd = noise_scale * np.sqrt(nz["sigma_dn"] ** 2 + nz["shot_dn"] ** 2 * enc / 255.0)
    enc = enc + sd * rng.standard_normal(enc.shape, dtype=np.float32)
    out = np.clip(np.rint(enc), 0, 255).astype(np.uint8)
    if scene.jpeg_quality is not None:
        ok, buf = cv2.imencode(".jpg", cv2.cvtColor(out, cv2.COLOR_RGB2BGR),
                               [cv2.IMWRITE_JPEG_QUALITY, int(scene.jpeg_quality)])
        out = cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    return out


def render(calib, scene, supersample: int | None = None, noise_scale: float = 1.0,
           line_step_mm: float = 50.0):
    """Render the camera image of a scene and its ground truth.

    Parameters
    ----------
    calib : Calibration (or ``"reference"``, ``"knocked"``, a YAML path); None
        for the scene's own ``calibration`` (a path relative to the scene
        file), else the reference robot
    scene : Scene, a preset name or a scene YAML path
    supersample : samples per pixel (a square: 1, 4, 9, 16); default the scene's (4)
    noise_scale : multiplies the scene's sensor noise (2 doubles it)
    line_step_mm : spacing of the line-centre truth points along the lines

    Returns
    -------
    image : (H, W, 3) uint8 RGB
    truth : dict (see :func:`truth_keys`), saved by :func:`save_truth`
    """
    scene = load_scene(scene)
    if calib is None:
        calib = scene_calibration(scene)
    calib = resolve_calibration(calib)
    k2 = scene.supersample if supersample is None else int(supersample)
    k = math.isqrt(k2)
    if k < 1 or k * k != k2:
        raise SceneError(scene.source, "supersample", f"expected a square number of samples per pixel, got {k2}")
    field = load_field(scene.field)
    world = _World(calib, scene, field)
    W, H = calib.image_size
    vv, uu = np.mgrid[0:H, 0:W].astype(np.float64)
    uu, vv = uu.ravel(), vv.ravel()
    lin = np.zeros((H * W, 3))
    centre_label = centre_dist = None
    any_masked = np.zeros(H * W, bool)
    first = None
    agree = np.ones(H * W, bool)
    dist_sum = np.zeros(H * W)
    for du, dv in _sample_offsets(k):
        rgb, lab, dist = world.shade(uu + du, vv + dv)
        lin += rgb
        any_masked |= np.isin(lab, MASKED_LABELS)
        dist_sum += dist
        if first is None:
            first = lab
        else:
            agree &= lab == first
        if du == 0 and dv == 0:
            centre_label, centre_dist = lab, dist
    lin /= k * k
    if centre_label is None:
        # even k: the centre is not a sample.  Where all samples agree the
        # centre does too (every labelled region is far wider than a pixel);
        # trace the centres of the other pixels for the truth.
        centre_label = first.copy()
        centre_dist = dist_sum / (k * k)
        idx = np.nonzero(~agree)[0]
        if idx.size:
            _, lab, dist = world.shade(uu[idx], vv[idx], want_rgb=False)
            centre_label[idx] = lab
    labels = centre_label.reshape(H, W)
    dist = centre_dist.reshape(H, W)
    image = _camera(calib, scene, lin.reshape(H, W, 3), dist, noise_scale)
    truth = _truth(calib, scene, field, world, labels, k * k, noise_scale, line_step_mm)
    # conservative mask: 0 where any sample of the pixel (or its centre) is masked
    truth["mask_strict"] = (truth["mask"] & ~any_masked.reshape(H, W)).astype(np.uint8)
    return image, truth


def _fit_ellipse(u, v):
    """(cx, cy, a, b, angle_deg): semi-axes a >= b, angle of the a axis in the
    image-angle convention (counter-clockwise from +u, v down), in [0, 180)."""
    import cv2

    (cx, cy), (w, h), ang = cv2.fitEllipse(np.c_[u, v].astype(np.float32))
    if w >= h:
        a, b, th = 0.5 * w, 0.5 * h, ang
    else:
        a, b, th = 0.5 * h, 0.5 * w, ang + 90.0
    # OpenCV's angle turns +u towards +v (clockwise on screen)
    return np.array([cx, cy, a, b, (-th) % 180.0])


def _truth(calib, scene, field, world, labels, samples, noise_scale, line_step_mm):
    W, H = calib.image_size
    mask = (~np.isin(labels, MASKED_LABELS)).astype(np.uint8)
    dmap = compute_map(calib, mask=mask)
    rim = analysis.rim_in_image(calib)
    lens_c = np.array(analysis.lens_centre_in_image(calib))
    # the robot's top: its centre and front, traced onto the plane of the top
    plate = plate_calibration(calib, world.top_h)
    r = scene.robot
    front_x = r["radius_mm"] - (r["notch_depth_mm"] if r["front"] == "notch" else
                                r["radius_mm"] - math.sqrt(r["radius_mm"] ** 2 - (0.5 * r["front_size_mm"]) ** 2))
    outline = world.outline_points()
    pu, pv, pst = project.pixel_from_ground(plate, np.r_[0.0, front_x, outline[:, 0]], np.r_[0.0, 0.0, outline[:, 1]])
    robot_c = np.array([pu[0], pv[0]])
    heading = float(_image_angle(pu[1] - pu[0], pv[1] - pv[0]))
    # posts: image of each post's axis where it meets the mirror; width from its two edges
    P = world.post_c
    ytop = world.post_top
    dirn = P / np.linalg.norm(P, axis=1, keepdims=True)
    perp = np.c_[-dirn[:, 1], dirn[:, 0]] * world.post_r
    pts = np.concatenate([P, P + perp, P - perp])
    pts3 = np.c_[pts[:, 0], np.full(len(pts), ytop), pts[:, 1]]
    qu, qv = project.pixel_from_camera_point(calib, pts3)
    ang = _image_angle(qu - lens_c[0], qv - lens_c[1])
    post_angles = ang[:3]
    e1, e2 = ang[3:6], ang[6:9]
    post_widths = np.abs((e1 - e2 + 180.0) % 360.0 - 180.0)
    # line-centre points that the camera really sees (the exact sub-pixel ray
    # reaches the carpet, and the pixel is not masked)
    pf = field.sample_centre_points(line_step_mm)
    xr, yr = robot_from_field(world.pose, pf[:, 0], pf[:, 1])
    lu, lv, lst = project.pixel_from_ground(calib, xr, yr)
    ok = lst == trace.VALID
    if ok.any():
        _, lab, _ = world.shade(lu[ok], lv[ok], want_rgb=False)
        vis = lab == GROUND
        iu = np.clip(np.rint(lu[ok]).astype(int), 0, W - 1)
        iv = np.clip(np.rint(lv[ok]).astype(int), 0, H - 1)
        vis &= mask[iv, iu] == 1
        ok[np.nonzero(ok)[0][~vis]] = False
    scene_doc = scene.to_dict()
    scene_doc["supersample"] = samples
    import yaml

    truth = {
        "calibration_yaml": calib.to_yaml(),
        "scene_yaml": yaml.safe_dump(scene_doc, sort_keys=False, default_flow_style=None),
        "noise_scale": float(noise_scale),
        "x_mm": dmap.x_mm, "y_mm": dmap.y_mm, "status": dmap.status,
        "mask": mask, "labels": labels.astype(np.uint8),
        "rim_center_px": np.array(rim["center_px"]), "rim_radius_px": float(rim["radius_px"]),
        "rim_ellipse": _fit_ellipse(rim["u"], rim["v"]),
        "rim_points_px": np.c_[rim["u"], rim["v"]],
        "lens_center_px": lens_c,
        "robot_center_px": robot_c,
        "body_outline_px": np.c_[pu[2:], pv[2:]],
        "robot_top_height_mm": float(world.top_h),
        "heading_deg": heading,
        "post_angles_deg": np.asarray(post_angles, float),
        "post_widths_deg": np.asarray(post_widths, float),
        "post_tops_px": np.c_[qu[:3], qv[:3]],
        "line_points_px": np.c_[lu[ok], lv[ok]],
        "line_points_field_mm": pf[ok],
        "line_points_robot_mm": np.c_[xr[ok], yr[ok]],
        "pose": np.array([world.pose[0], world.pose[1], world.pose[2]]),
        "field_name": field.name,
        "line_width_mm": float(field.line_width_mm),
    }
    return truth


_STR_KEYS = ("calibration_yaml", "scene_yaml", "field_name")


def save_truth(path, truth: dict) -> None:
    """Write a truth dict as ``.npz`` (atomically; strings as 0-d arrays)."""
    arrays = {k: np.asarray(v) for k, v in truth.items()}

    def write(tmp):
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)

    write_with(path, write)


def load_truth(path) -> dict:
    """Read a truth file written by :func:`save_truth`: strings back as
    ``str``, scalars as ``float``, arrays as arrays."""
    path = Path(path)
    try:
        npz = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except Exception as exc:
        raise InputError(f"{path}: not a catamap truth file (.npz): {exc}") from None
    with npz:
        missing = [k for k in ("calibration_yaml", "scene_yaml", "mask", "line_points_px") if k not in npz.files]
        if missing:
            raise InputError(f"{path}: missing key {missing[0]!r}; not a truth file written by catamap render")
        out = {}
        for k in npz.files:
            a = npz[k]
            if k in _STR_KEYS:
                out[k] = str(a)
            elif a.ndim == 0:
                out[k] = float(a)
            else:
                out[k] = a
    return out
