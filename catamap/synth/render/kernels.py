"""The compiled intersection kernels of the renderer: what each sample's
ray meets, nearest first.

* :func:`_camera_side_kernel`: the lens ray from the pinhole up to the mirror
  (the posts that hold the mirror, the mount ring off the mirror);
* :func:`_intersect_kernel`: the reflected ray (from
  ``trace.mirror_rays_from_pixel``) against the lens body, the robot's top,
  the goals, the ground and the room.

Frames: H and D in the camera frame, the robot frame by (R, O) of
``trace.robot_from_camera``, the field frame by the robot's pose.
"""

from __future__ import annotations

import math

import numpy as np

from catamap.synth.render.labels import MOUNT, POST
from catamap.util.jit import jit, pjit, prange


@pjit
def _camera_side_kernel(st, hit, lens_dir, post_c, post_r, bottom, post_top, label, dist):
    """Camera side of each sample: the lens ray from the pinhole runs up to
    the mirror hit (or, off the mirror, up to the posts' tops).  label: POST
    where it passes through a vertical post (a cylinder along +Y from
    ``bottom`` up), MOUNT off the mirror, 255 to continue to the world side;
    dist: pinhole-to-mirror distance (NaN off the mirror)."""
    for i in prange(st.shape[0]):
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



@jit(inline="always")
def _lens_body_entry(hx, hy, hz, dx, dy, dz, rl, ltop):
    """Distance to the lens body along a ray (inf if missed): a cylinder of
    radius rl about the camera's +Y axis, its cap at y = ltop."""
    best = np.inf
    if dy < 0.0:
        t = (ltop - hy) / dy
        x, z = hx + t * dx, hz + t * dz
        if t > 0.0 and x * x + z * z <= rl * rl:
            best = t
    a = dx * dx + dz * dz
    c = hx * hx + hz * hz - rl * rl
    if a > 0.0 and c > 0.0:
        b = 2.0 * (hx * dx + hz * dz)
        disc = b * b - 4.0 * a * c
        if disc >= 0.0:
            t = (-b - math.sqrt(disc)) / (2.0 * a)
            if t > 0.0 and hy + t * dy <= ltop and t < best:
                best = t
    return best


@jit(inline="always")
def _plate_entry(hy, dy, rx, ry, rz, ex, ey, ez, top_y, ax, ay, az, Rb, half, cut, kind):
    """(t, xp, yp): where a ray meets the plane of the robot's top, square to
    the mirror axis at camera-frame y = ``top_y`` (the ray: camera-frame
    height ``hy`` and direction ``dy``; robot-frame point r, direction e),
    as the robot-frame point (xp, yp) that the top's point carried along the
    axis (robot-frame direction a) reaches on the ground (NaN if the ray
    runs upwards), and its distance t if that point lies inside the outline
    (a circle of radius Rb; front ``kind`` 0 notch, 1 flat, 2 none, 3 bump,
    world.FRONT_CODES), else inf."""
    if dy >= 0.0:
        return np.inf, np.nan, np.nan
    t = (top_y - hy) / dy
    s = (rz + t * ez) / az
    xp, yp = rx + t * ex - s * ax, ry + t * ey - s * ay
    inside = xp * xp + yp * yp <= Rb * Rb
    if kind == 1.0:
        inside = inside and xp <= cut
    elif kind == 0.0:
        inside = inside and not (xp > cut and abs(yp) < half)
    elif kind == 3.0:
        inside = inside or (0.0 < xp <= cut and abs(yp) < half)
    return (t if t > 0.0 and inside else np.inf), xp, yp


@jit(inline="always")
def _nets_entry(fx, fy, fz, gx, gy, gz, nets, best):
    """(t, hit): the nearest strand of a goal net nearer than ``best`` along a
    field-frame ray.  A net row is (axis, plane value, a0, a1, b0, b1): the
    plane axis = value, bounded in the two other coordinates."""
    hit = False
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
                best, hit = t, True
    return best, hit


@pjit
def _intersect_kernel(H, D, R, O, prm, boxes, nets, k, t_out, P, plate_xy, is_net, on_wall):
    """Nearest scene object along each reflected ray (not a tracer: the rays
    come from trace.mirror_rays_from_pixel).  k: 0 lens, 1 robot top, 2 goal,
    3 ground, 4 room (walls, ceiling), 5 + i obstacle i (the boxes after the
    goals' ``prm[13]``).  P: the hit point, field frame."""
    rl, ltop, top_y, Rb, half, cut, flat = prm[0], prm[1], prm[2], prm[3], prm[4], prm[5], prm[6]
    px0, py0, hd, wx, wy, wh = prm[7], prm[8], prm[9], prm[10], prm[11], prm[12]
    n_goal = int(prm[13])
    ch, sh = math.cos(hd), math.sin(hd)
    for i in prange(H.shape[0]):
        hx, hy, hz = H[i, 0], H[i, 1], H[i, 2]
        dx, dy, dz = D[i, 0], D[i, 1], D[i, 2]
        best, kind = np.inf, 4
        t = _lens_body_entry(hx, hy, hz, dx, dy, dz, rl, ltop)
        if t < best:
            best, kind = t, 0
        # robot frame
        qx, qy, qz = hx - O[0], hy - O[1], hz - O[2]
        rx = R[0, 0] * qx + R[0, 1] * qy + R[0, 2] * qz
        ry = R[1, 0] * qx + R[1, 1] * qy + R[1, 2] * qz
        rz = R[2, 0] * qx + R[2, 1] * qy + R[2, 2] * qz
        ex = R[0, 0] * dx + R[0, 1] * dy + R[0, 2] * dz
        ey = R[1, 0] * dx + R[1, 1] * dy + R[1, 2] * dz
        ez = R[2, 0] * dx + R[2, 1] * dy + R[2, 2] * dz
        t, plate_xy[i, 0], plate_xy[i, 1] = _plate_entry(hy, dy, rx, ry, rz, ex, ey, ez, top_y, R[0, 1], R[1, 1],
                                                         R[2, 1], Rb, half, cut, flat)
        if t < best:
            best, kind = t, 1
        t_ground = -rz / ez if ez < 0.0 else np.inf
        # field frame
        fx, fy, fz = px0 + ch * rx - sh * ry, py0 + sh * rx + ch * ry, rz
        gx, gy, gz = ch * ex - sh * ey, sh * ex + ch * ey, ez
        net = False
        for j in range(boxes.shape[0]):
            t = _box_entry(fx, fy, fz, gx, gy, gz, boxes[j])
            if t < best:
                best, kind, net = t, (2 if j < n_goal else 5 + j - n_goal), False
        t, hit = _nets_entry(fx, fy, fz, gx, gy, gz, nets, best)
        if hit:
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
