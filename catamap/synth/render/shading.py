"""The colour and label of every sample of a render: what its ray meets,
first on the camera side (posts, mount ring), then, reflected by the mirror,
in the world (lens body, robot top, goals, carpet and lines, room)."""

from __future__ import annotations

import numpy as np

from catamap.model import trace
from catamap.synth.render.colour import linear_rgb
from catamap.synth.render.kernels import _camera_side_kernel, _intersect_kernel
from catamap.synth.render.labels import BODY, GOAL, GROUND, LENS, MOUNT, OBSTACLE, POST, SURROUNDINGS
from catamap.synth.render.world import World, front_geometry

MIRROR_REFLECTANCE = 0.9


def shade(world: World, u: np.ndarray, v: np.ndarray,
          want_rgb: bool = True) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
    """Colour, label and mirror distance of samples at sub-pixels (u, v).

    Parameters
    ----------
    world : World
    u, v : array_like, (n,) or any shape (flattened)
        Sub-pixel positions, px.
    want_rgb : bool
        False skips the colours (labels only, for the truth).

    Returns
    -------
    rgb : (n, 3) float64 linear RGB, or None without ``want_rgb``
    label : (n,) uint8, the codes of :mod:`catamap.synth.render.labels`
    dist : (n,) float64, pinhole-to-mirror distance (mm), NaN off the mirror
    """
    calib, sc = world.calib, world.scene
    u = np.ascontiguousarray(u, np.float64).ravel()
    v = np.ascontiguousarray(v, np.float64).ravel()
    n = u.size
    st, hit, dirc = trace.mirror_rays_from_pixel(calib, u, v)
    # camera side: the lens ray from the pinhole up to the mirror hit
    lens_dir = trace.camera_rays_from_pixel(calib, u, v)
    label = np.empty(n, np.uint8)
    dist = np.empty(n)
    _camera_side_kernel(st, hit, lens_dir, world.post_c, world.post_r, world.post_bottom, world.post_top,
                        label, dist)
    blocked = label == POST
    ray = label == 255
    label[ray] = GROUND  # replaced below by the world side
    rgb = np.zeros((n, 3)) if want_rgb else None
    if want_rgb:
        m = label == MOUNT
        if m.any():
            rgb[m] = linear_rgb(sc.mount_rgb) * (1 + 0.15 * world.noise(u[m], v[m], 6.0, 7))[:, None]
        rgb[blocked] = linear_rgb(sc.posts["rgb"]) * (1 + 0.1 * world.noise(u[blocked], v[blocked], 3.0, 7))[:, None]
    idx = np.nonzero(ray)[0]
    if idx.size:
        lab, col = _world_side(world, hit[idx], dirc[idx], want_rgb)
        label[idx] = lab
        if want_rgb:
            rgb[idx] = col * MIRROR_REFLECTANCE
    return rgb, label, dist


def _intersect(world: World, H, D):
    """The kernel's nearest object along reflected rays (camera-frame H, D):
    kind k (n,), field-frame hit P (n, 3), robot-top plane point (n, 2),
    net strand (n,) and wall-not-ceiling (n,)."""
    sc = world.scene
    n = H.shape[0]
    r = sc.robot
    code, half, cut = front_geometry(r)
    params = np.array([sc.lens["radius_mm"], sc.lens["top_mm"], world.top_y, r["radius_mm"], half, cut,
                       float(code), *world.pose, *world.wall_half, world.wall_h, float(world.n_goal_boxes)])
    k = np.empty(n, np.int64)
    t_sel = np.empty(n)
    P = np.empty((n, 3))
    plate_xy = np.empty((n, 2))
    is_net = np.empty(n, np.bool_)
    on_wall = np.empty(n, np.bool_)
    _intersect_kernel(np.ascontiguousarray(H), np.ascontiguousarray(D), world.R, world.O, params,
                      world.boxes, world.nets_arr, k, t_sel, P, plate_xy, is_net, on_wall)
    return k, t_sel, P, plate_xy, is_net, on_wall


def _mirror_posts_entry(world: World, H: np.ndarray, D: np.ndarray) -> np.ndarray:
    """(n,) distance along reflected rays (camera-frame H, unit D) to the
    nearest post seen in the mirror (a cylinder along +Y from the robot's
    top to the rim's plane); inf where none is met."""
    cx, cz = world.post_c[:, 0], world.post_c[:, 1]
    ox, oz = H[:, 0, None] - cx, H[:, 2, None] - cz
    a = (D[:, 0] ** 2 + D[:, 2] ** 2)[:, None]
    b = 2.0 * (D[:, 0, None] * ox + D[:, 2, None] * oz)
    c = ox * ox + oz * oz - world.post_r ** 2
    disc = b * b - 4.0 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (-b - np.sqrt(disc)) / (2.0 * a)
    y = H[:, 1, None] + t * D[:, 1, None]
    ok = (disc >= 0) & (t > 0) & (y >= world.post_bottom) & (y <= world.post_top)
    return np.where(ok, t, np.inf).min(axis=1)


def _world_side(world: World, H, D, want_rgb):
    """Nearest object along reflected rays (camera-frame H, D): label and colour."""
    sc = world.scene
    n = H.shape[0]
    k, t_sel, P, plate_xy, is_net, on_wall = _intersect(world, H, D)
    post = _mirror_posts_entry(world, H, D) < t_sel if world.posts_in_mirror else np.zeros(n, bool)
    k[post] = -1
    label = np.array([LENS, BODY, GOAL, GROUND, SURROUNDINGS, OBSTACLE], np.uint8)[np.clip(k, 0, 5)]
    label[post] = POST
    xp, yp = plate_xy[:, 0], plate_xy[:, 1]
    # the ground beyond the carpet is floor, not carpet
    g = k == 3
    off_carpet = g & ((np.abs(P[:, 0]) > world.carpet_half[0]) | (np.abs(P[:, 1]) > world.carpet_half[1]))
    label[off_carpet] = SURROUNDINGS
    if not want_rgb:
        return label, None
    rgb = np.zeros((n, 3))
    m = k == 0
    rgb[m] = linear_rgb(sc.lens["rgb"]) * (0.92 + 0.05 * world.noise(P[m, 0], P[m, 2], 4.0, 6))[:, None]
    m = k == 1
    rgb[m] = linear_rgb(sc.robot["rgb"]) * (1 + 0.2 * world.noise(xp[m], yp[m], 40.0, 6))[:, None]
    m = k == 2
    if m.any():
        base = np.where(is_net[m][:, None], linear_rgb([190, 190, 195]), linear_rgb([240, 240, 240]))
        rgb[m] = base * (1 + 0.05 * world.noise(P[m, 0] + P[m, 1], P[m, 2], 30.0, 5))[:, None]
    for i, ob in enumerate(sc.obstacles):
        m = k == 5 + i
        if m.any():
            # a matt block, darker towards the floor
            shade = (0.75 + 0.25 * np.clip(P[m, 2] / ob["height_mm"], 0.0, 1.0)) * \
                (1 + 0.15 * world.noise(P[m, 0] + P[m, 1], P[m, 2], 60.0, 5))
            rgb[m] = linear_rgb(ob["rgb"]) * shade[:, None]
    m = g & ~off_carpet
    if m.any():
        rgb[m] = _carpet(world, P[m, 0], P[m, 1])
    m = off_carpet
    if m.any():
        fl = linear_rgb(sc.surroundings["floor_rgb"])
        nz = 0.25 * world.noise(P[m, 0], P[m, 1], 700.0, 4) + 0.1 * world.noise(P[m, 0], P[m, 1], 40.0, 4)
        rgb[m] = fl * (1 + nz)[:, None]
    m = k == 4
    if m.any():
        rgb[m] = _room(world, P[m], on_wall[m])
    if post.any():
        rgb[post] = linear_rgb(sc.posts["rgb"]) * (1 + 0.1 * world.noise(H[post, 0], H[post, 2], 3.0, 7))[:, None]
    return label, rgb


def _carpet(world: World, X, Y):
    sc, f = world.scene, world.field
    tex = sc.carpet["texture"]
    nz = world.noise.octaves(X, Y, (1800.0, 330.0, 18.0), (0.6, 0.3, 0.35), (0, 1, 2))
    rgb = linear_rgb(sc.carpet["rgb"])[None, :] * (1 + tex * nz)[:, None]
    on_line = f.covered(X, Y)
    if on_line.any():
        ln = linear_rgb(sc.carpet["line_rgb"]) * (1 + 0.4 * tex * nz[on_line])[:, None]
        rgb[on_line] = ln
    return rgb


def _room(world: World, P, on_wall):
    """Walls (people, furniture: seeded noisy texture) and the ceiling."""
    sc = world.scene.surroundings
    n = P.shape[0]
    wx, wy = world.wall_half
    X, Y, Z = P[:, 0], P[:, 1], P[:, 2]
    # perimeter coordinate, counter-clockwise from the (+x, -y) corner
    s = np.where(np.abs(np.abs(X) - wx) < np.abs(np.abs(Y) - wy),
                 np.where(X > 0, Y + wy, 2 * wy + 2 * wx + (wy - Y)),
                 np.where(Y > 0, 2 * wy + (wx - X), 4 * wy + 2 * wx + (X + wx)))
    n_big, n_fine, n_mid = (world.noise(s, Z, 900.0, 3), world.noise(s, Z, 45.0, 4),
                            world.noise(s, Z, 160.0, 5))
    # clutter: colour blotches at two scales, so the far field is busy like a real lab's
    chroma = np.stack([world.noise(s + 7e4 * c, Z, 350.0, 6) for c in range(3)], axis=1)
    wall = linear_rgb(sc["wall_rgb"])[None, :] * (1 + 0.25 * n_big + 0.12 * n_fine + 0.08 * n_mid)[:, None]
    wall *= 1 + 0.35 * chroma
    wall[Z < 950] *= 0.75
    for s0, s1, z1, col in world.furniture:
        m = (s >= s0) & (s <= s1) & (Z <= z1)
        if m.any():
            shelf = np.where(np.mod(Z[m], 380.0) < 40.0, 0.5, 1.0)   # shelves, table edges
            wall[m] = col * (shelf * (1 + 0.35 * n_mid[m] + 0.2 * n_fine[m]))[:, None]
    for sp, shirt, trousers, k in world.people:
        ds = np.abs(s - sp)
        near = ds < 230 * k
        if not near.any():
            continue
        legs = near & (ds < 170 * k) & (Z < 850 * k)
        torso = near & (Z >= 850 * k) & (Z < 1450 * k)
        head = near & (((ds / (110 * k)) ** 2 + ((Z - 1570 * k) / (130 * k)) ** 2) < 1)
        wall[legs] = trousers * (1 + 0.1 * n_fine[legs])[:, None]
        wall[torso] = shirt * (1 + 0.2 * n_mid[torso])[:, None]
        wall[head] = linear_rgb([190, 150, 120])
    ceil = linear_rgb(sc["ceiling_rgb"])[None, :] * (1 + 0.05 * world.noise(X, Y, 500.0, 3))[:, None]
    for lx, ly in world.lamps:
        lamp = (np.abs(X - lx) < 600) & (np.abs(Y - ly) < 150)
        ceil[lamp] = 1.6
    out = np.where(on_wall[:, None], wall, ceil)
    return np.clip(out, 0.0, 2.0)[:n]
