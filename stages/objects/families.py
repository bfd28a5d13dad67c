"""Procedural object families: each category draws an instance's convex parts from its own
shape distribution. A family is `fn(rng) -> list[(N, 3) point sets]`; the object is the union
of the parts' convex hulls (any size/position: geometry normalises it to the unit sphere).

One part = a convex object (its hull is its collision piece); several = a concave object whose
convex decomposition is the parts themselves.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from .shapes import (annulus, box, circle, fibonacci_sphere, prism, revolve, rot_x, rot_y, rot_z,
                     shell, superellipsoid, tube)

Family = Callable[[np.random.Generator], list[np.ndarray]]
FAMILIES: dict[str, Family] = {}
"""category name -> family, in registration order."""


def family(name: str) -> Callable[[Family], Family]:
    def register(fn: Family) -> Family:
        FAMILIES[name] = fn
        return fn
    return register


def _arc(radius: float, a0: float, a1: float, n: int, plane: str = "xz") -> np.ndarray:
    a = np.linspace(a0, a1, n)
    c, s = radius * np.cos(a), radius * np.sin(a)
    z = np.zeros(n)
    return np.stack([c, z, s] if plane == "xz" else [c, s, z], axis=1)


# ---- convex families --------------------------------------------------------------------------

@family("box")
def _box(r):
    return [box(tuple(r.uniform(0.3, 1.0, 3)))]


@family("book")
def _book(r):
    return [box((r.uniform(0.6, 1.0), r.uniform(0.4, 0.8), r.uniform(0.06, 0.18)))]


@family("ball")
def _ball(r):
    return [fibonacci_sphere(64, radii=tuple(r.uniform(0.95, 1.0, 3))) @ rot_z(r.uniform(0, np.pi)).T]


@family("ellipsoid")
def _ellipsoid(r):
    return [fibonacci_sphere(64, radii=tuple(r.uniform(0.4, 1.0, 3)))]


@family("egg")
def _egg(r):
    a, k = r.uniform(0.65, 0.8), r.uniform(0.08, 0.2)
    t = np.linspace(-np.pi / 2, np.pi / 2, 8)[1:-1]
    prof = [(0.0, -1.0)] + [(a * np.cos(x) * (1.0 + k * np.sin(x)), np.sin(x)) for x in t] + [(0.0, 1.0)]
    return [revolve(prof, 10)]


@family("can")
def _can(r):
    rad, h = r.uniform(0.4, 0.7), r.uniform(0.8, 1.6)
    return [revolve([(rad, 0.0), (rad, h)], 24)]


@family("puck")
def _puck(r):
    return [revolve([(1.0, 0.0), (1.0, r.uniform(0.15, 0.4))], 24)]


@family("cone")
def _cone(r):
    return [revolve([(r.uniform(0.4, 0.8), 0.0), (0.0, r.uniform(0.8, 1.6))], 32)]


@family("frustum")
def _frustum(r):
    r0 = r.uniform(0.5, 0.9)
    return [revolve([(r0, 0.0), (r0 * r.uniform(0.3, 0.7), r.uniform(0.5, 1.2))], 24)]


@family("pyramid")
def _pyramid(r):
    n = int(r.integers(3, 7))
    base = circle(n, r.uniform(0.6, 1.0), 0.0, r.uniform(0, np.pi))
    return [np.concatenate([base, [[0.0, 0.0, r.uniform(0.6, 1.4)]]])]


@family("wedge")
def _wedge(r):
    a, h = r.uniform(0.6, 1.2), r.uniform(0.3, 0.8)
    tri = np.array([[0.0, 0.0], [a, 0.0], [0.0, h]])
    return [prism(tri, 0.0, r.uniform(0.4, 1.0)) @ rot_x(np.pi / 2)]


@family("prism")
def _prism(r):
    n = int(r.integers(5, 9))
    return [prism(circle(n, r.uniform(0.4, 0.7))[:, :2], 0.0, r.uniform(0.3, 1.5))]


@family("capsule")
def _capsule(r):
    rad, h = r.uniform(0.25, 0.5), r.uniform(0.5, 1.4)
    cap = [(rad * np.cos(x), rad * np.sin(x)) for x in np.linspace(0, np.pi / 2, 4)[:-1]]
    prof = [(0.0, -h / 2 - rad)] + [(c, -h / 2 - s) for c, s in cap[::-1]] + [(c, h / 2 + s) for c, s in cap] + [(0.0, h / 2 + rad)]
    return [revolve(prof, 10)]


@family("superquadric_boxy")
def _sq_boxy(r):
    return [superellipsoid(tuple(r.uniform(0.4, 1.0, 3)), r.uniform(0.2, 0.6), r.uniform(0.2, 0.6))]


@family("superquadric_round")
def _sq_round(r):
    return [superellipsoid(tuple(r.uniform(0.4, 1.0, 3)), r.uniform(0.7, 1.3), r.uniform(0.7, 1.3))]


@family("superquadric_cylinder")
def _sq_cyl(r):
    return [superellipsoid(tuple(r.uniform(0.4, 1.0, 3)), r.uniform(0.2, 0.5), r.uniform(0.8, 1.2))]


@family("superquadric_diamond")
def _sq_diamond(r):
    return [superellipsoid(tuple(r.uniform(0.4, 1.0, 3)), r.uniform(1.4, 1.9), r.uniform(1.4, 1.9))]


@family("polytope")
def _polytope(r):
    n = int(r.integers(6, 30))
    p = r.normal(size=(n, 3)) * r.uniform(0.4, 1.0, 3)
    return [p]


@family("polytope_round")
def _polytope_round(r):
    n = int(r.integers(20, 64))
    p = r.normal(size=(n, 3))
    return [p / np.linalg.norm(p, axis=1, keepdims=True) * r.uniform(0.5, 1.0, 3)]


@family("dice")
def _dice(r):
    c = r.uniform(0.15, 0.35)
    pts = [(s * x, t * y, u * z) for s in (-1, 1) for t in (-1, 1) for u in (-1, 1)
           for x, y, z in ((1, 1 - c, 1 - c), (1 - c, 1, 1 - c), (1 - c, 1 - c, 1))]
    return [np.array(pts)]


@family("lemon")
def _lemon(r):
    a = r.uniform(0.45, 0.75)
    z = np.linspace(-1, 1, 7)
    prof = [(a * np.cos(np.pi / 2 * x) ** 0.8 if abs(x) < 1 else 0.0, x) for x in z]
    return [revolve(prof, 10)]


@family("bar_soap")
def _bar_soap(r):
    return [superellipsoid((1.0, r.uniform(0.5, 0.7), r.uniform(0.25, 0.4)), r.uniform(0.3, 0.5), r.uniform(0.3, 0.6))]


# ---- concave families (exact convex decompositions) ----------------------------------------

def _cup_parts(r, rad, h, taper, wall, n_seg):
    bottom_r = rad * taper
    parts = annulus(n_seg, (bottom_r - wall, rad - wall), (bottom_r, rad), (wall, h))
    parts.append(revolve([(bottom_r, 0.0), (bottom_r, wall)], n_seg))
    return parts


@family("mug")
def _mug(r):
    rad, h, wall = r.uniform(0.45, 0.6), r.uniform(0.8, 1.3), r.uniform(0.05, 0.08)
    parts = _cup_parts(r, rad, h, 1.0, wall, 16)
    hr, tr = r.uniform(0.22, 0.35) * h, r.uniform(0.04, 0.07)
    zc = r.uniform(0.45, 0.55) * h
    path = _arc(hr, -np.pi / 2, np.pi / 2, 7) + np.array([rad - 0.5 * wall, 0.0, zc])
    return parts + tube(path, tr, 8)


@family("cup")
def _cup(r):
    return _cup_parts(r, r.uniform(0.45, 0.65), r.uniform(0.7, 1.4), r.uniform(0.65, 0.9), r.uniform(0.04, 0.07), 16)


@family("bucket")
def _bucket(r):
    rad, h = r.uniform(0.5, 0.7), r.uniform(0.7, 1.1)
    parts = _cup_parts(r, rad, h, r.uniform(0.75, 0.9), 0.05, 16)
    path = _arc(rad * 0.97, 0.0, np.pi, 9) + np.array([0.0, 0.0, h * 0.97])
    return parts + tube(path, 0.035, 6)


@family("bowl")
def _bowl(r):
    rad, wall = 1.0, r.uniform(0.06, 0.12)
    lip = r.uniform(-0.1, 0.25)
    elev = np.linspace(-np.pi / 2, lip, 4)
    return shell(10, elev, rad - wall, rad)


@family("pan")
def _pan(r):
    rad, h, wall = 0.6, r.uniform(0.12, 0.25), 0.04
    parts = _cup_parts(r, rad, h, r.uniform(0.85, 1.0), wall, 16)
    L = r.uniform(0.6, 1.0)
    parts.append(box((L / 2, 0.06, 0.03), (rad + L / 2 - 0.02, 0.0, h * 0.8)))
    return parts


@family("tray")
def _tray(r):
    a, b, h, w = r.uniform(0.6, 1.0), r.uniform(0.4, 0.8), r.uniform(0.1, 0.3), 0.05
    return [box((a, b, w / 2), (0, 0, w / 2)),
            box((w / 2, b, h / 2), (a - w / 2, 0, h / 2 + w)), box((w / 2, b, h / 2), (-a + w / 2, 0, h / 2 + w)),
            box((a - w, w / 2, h / 2), (0, b - w / 2, h / 2 + w)), box((a - w, w / 2, h / 2), (0, -b + w / 2, h / 2 + w))]


@family("bottle")
def _bottle(r):
    rb, h = r.uniform(0.3, 0.45), r.uniform(1.2, 2.0)
    rn, hs, hn = rb * r.uniform(0.3, 0.45), r.uniform(0.15, 0.3) * h, r.uniform(0.15, 0.25) * h
    body = revolve([(rb, 0.0), (rb, h - hs - hn)], 16)
    shoulder = revolve([(rb, h - hs - hn), (rn, h - hn)], 16)
    neck = revolve([(rn, h - hn), (rn, h)], 12)
    cap = revolve([(rn * 1.15, h - 0.25 * hn), (rn * 1.15, h + 0.02 * h)], 12)
    return [body, shoulder, neck, cap]


@family("vase")
def _vase(r):
    rb, h = r.uniform(0.3, 0.5), r.uniform(1.0, 1.8)
    mid, neck, lip = rb * r.uniform(1.1, 1.4), rb * r.uniform(0.4, 0.6), rb * r.uniform(0.6, 0.9)
    z = [0.0, 0.4 * h, 0.8 * h, h]
    rs = [rb, mid, neck, lip]
    return [revolve([(rs[i], z[i]), (rs[i + 1], z[i + 1])], 16) for i in range(3)]


@family("jar")
def _jar(r):
    rb, h = r.uniform(0.5, 0.7), r.uniform(0.7, 1.2)
    lid_r = rb * r.uniform(0.75, 0.9)
    return [revolve([(rb, 0.0), (rb, h)], 20), revolve([(lid_r, h), (lid_r, h + r.uniform(0.1, 0.2))], 20)]


@family("knob")
def _knob(r):
    rs, hs = r.uniform(0.15, 0.3), r.uniform(0.3, 0.7)
    rc, hc = r.uniform(0.5, 0.8), r.uniform(0.25, 0.5)
    cap = [(rc * np.cos(x), hs + hc * np.sin(x)) for x in np.linspace(0, np.pi / 2, 5)[:-1]] + [(0.0, hs + hc)]
    return [revolve([(rs * 1.6, 0.0), (rs * 1.6, 0.06), (rs, 0.1), (rs, hs + 0.01)], 12),
            revolve([(rc * 0.8, hs)] + cap, 12)]


@family("mushroom")
def _mushroom(r):
    rs, hs, rc = r.uniform(0.15, 0.3), r.uniform(0.5, 1.0), r.uniform(0.5, 0.9)
    cap = [(rc * np.cos(x), hs + 0.6 * rc * np.sin(x)) for x in np.linspace(0, np.pi / 2, 5)[:-1]] + [(0.0, hs + 0.6 * rc)]
    return [revolve([(rs, 0.0), (rs * 0.8, hs + 0.01)], 12), revolve(cap, 12)]


@family("torus")
def _torus(r):
    R, a = 1.0, r.uniform(0.15, 0.4)
    return tube(_arc(R, 0.0, 2 * np.pi, 13, "xy")[:-1], a, 10, closed=True)


@family("ring_flat")
def _ring_flat(r):
    return annulus(16, (r.uniform(0.55, 0.8),) * 2, (1.0, 1.0), (0.0, r.uniform(0.1, 0.35)))


@family("pipe")
def _pipe(r):
    ro = r.uniform(0.3, 0.5)
    return annulus(12, (ro * r.uniform(0.6, 0.85),) * 2, (ro, ro), (0.0, r.uniform(1.0, 2.0)))


@family("l_bracket")
def _l_bracket(r):
    a, b, t, w = r.uniform(0.8, 1.4), r.uniform(0.5, 1.2), r.uniform(0.1, 0.25), r.uniform(0.2, 0.6)
    return [box((a / 2, w, t / 2), (a / 2, 0, t / 2)), box((t / 2, w, b / 2), (t / 2, 0, b / 2 + t))]


@family("t_bracket")
def _t_bracket(r):
    a, b, t, w = r.uniform(0.8, 1.4), r.uniform(0.5, 1.2), r.uniform(0.1, 0.25), r.uniform(0.2, 0.6)
    return [box((a / 2, w, t / 2), (0, 0, t / 2)), box((t / 2, w, b / 2), (0, 0, b / 2 + t))]


@family("u_bracket")
def _u_bracket(r):
    a, b, t, w = r.uniform(0.8, 1.4), r.uniform(0.4, 1.0), r.uniform(0.1, 0.25), r.uniform(0.2, 0.6)
    return [box((a / 2, w, t / 2), (0, 0, t / 2)),
            box((t / 2, w, b / 2), (a / 2 - t / 2, 0, b / 2 + t)), box((t / 2, w, b / 2), (-a / 2 + t / 2, 0, b / 2 + t))]


@family("cross")
def _cross(r):
    L, t = r.uniform(0.8, 1.2), r.uniform(0.1, 0.25)
    parts = [box((L, t, t)), box((t, L * r.uniform(0.5, 1.0), t))]
    if r.random() < 0.5:
        parts.append(box((t, t, L * r.uniform(0.4, 1.0))))
    return parts


@family("hammer")
def _hammer(r):
    L, rh = r.uniform(1.2, 2.0), r.uniform(0.06, 0.1)
    hx, hw = r.uniform(0.3, 0.5), r.uniform(0.08, 0.15)
    return [revolve([(rh, 0.0), (rh, L)], 10), box((hx, hw, hw * 1.3), (hx * r.uniform(-0.3, 0.3), 0, L + hw * 1.3 - 0.02))]


@family("spatula")
def _spatula(r):
    L, rh = r.uniform(1.0, 1.6), r.uniform(0.04, 0.07)
    bw, bl, bt = r.uniform(0.25, 0.4), r.uniform(0.4, 0.6), r.uniform(0.02, 0.04)
    handle = revolve([(rh, 0.0), (rh, L)], 8) @ rot_y(np.pi / 2).T
    blade = np.concatenate([box((0.01, 0.4 * bw, bt / 2), (L, 0, 0)), box((0.01, bw, bt / 2), (L + bl, 0, 0))])
    return [handle, blade]


@family("screwdriver")
def _screwdriver(r):
    rh, lh = r.uniform(0.12, 0.2), r.uniform(0.6, 0.9)
    rs, ls = r.uniform(0.03, 0.05), r.uniform(0.6, 1.0)
    return [revolve([(rh * 0.8, 0.0), (rh, 0.1), (rh, lh - 0.1), (rh * 0.7, lh)], 10),
            revolve([(rs, lh - 0.01), (rs, lh + ls), (0.005, lh + ls + 0.05)], 8)]


@family("wrench")
def _wrench(r):
    L, w, t = r.uniform(1.2, 1.8), r.uniform(0.08, 0.14), r.uniform(0.04, 0.07)
    rj = r.uniform(0.18, 0.25)
    jaw = annulus(6, (rj * 0.5,) * 2, (rj, rj), (-t, t), arc=(-np.pi * 0.75, np.pi * 0.75))
    jaw = [p + np.array([L / 2 + rj * 0.7, 0, 0]) for p in jaw]
    return [box((L / 2, w, t))] + jaw


@family("banana")
def _banana(r):
    R, ang, rad = 1.0, r.uniform(0.6, 1.2), r.uniform(0.12, 0.2)
    path = _arc(R, -ang / 2, ang / 2, 7)
    radius = rad * np.sin(np.linspace(0.15, np.pi - 0.15, 7)) ** 0.5
    return tube(path, radius, 8)


@family("dumbbell")
def _dumbbell(r):
    L, rb = r.uniform(0.6, 1.2), r.uniform(0.06, 0.12)
    re, le = r.uniform(0.25, 0.45), r.uniform(0.15, 0.35)
    bar = revolve([(rb, -L / 2), (rb, L / 2)], 10)
    ends = [revolve([(re, s * L / 2 - le / 2), (re, s * L / 2 + le / 2)], 12) for s in (-1, 1)]
    return [bar] + ends


@family("stool")
def _stool(r):
    a, t, h, lw = r.uniform(0.6, 1.0), r.uniform(0.06, 0.12), r.uniform(0.5, 1.0), r.uniform(0.05, 0.1)
    legs = [box((lw, lw, h / 2), (sx * (a - lw), sy * (a - lw), h / 2)) for sx in (-1, 1) for sy in (-1, 1)]
    return legs + [box((a, a, t / 2), (0, 0, h + t / 2))]


@family("snowman")
def _snowman(r):
    r0, k = r.uniform(0.45, 0.6), r.uniform(0.6, 0.8)
    r1 = r0 * k
    return [fibonacci_sphere(48, (r0,) * 3), fibonacci_sphere(48, (r1,) * 3, (0, 0, r0 + r1 * 0.8))]


@family("star_prism")
def _star_prism(r):
    n, ri, ro, h = int(r.integers(4, 7)), r.uniform(0.25, 0.4), 1.0, r.uniform(0.15, 0.4)
    core = prism(circle(n, ri, 0.0)[:, :2], 0.0, h)
    arms = []
    for i in range(n):
        a = 2 * np.pi * (i + 0.5) / n
        tri = np.array([[ri * np.cos(a - np.pi / n), ri * np.sin(a - np.pi / n)],
                        [ri * np.cos(a + np.pi / n), ri * np.sin(a + np.pi / n)],
                        [ro * np.cos(a), ro * np.sin(a)]])
        arms.append(prism(tri, 0.0, h))
    return [core] + arms


@family("gear")
def _gear(r):
    n, rr, th = int(r.integers(8, 14)), 0.8, r.uniform(0.15, 0.35)
    core = revolve([(rr, 0.0), (rr, th)], 2 * n)
    teeth = [box((0.12, 0.5 * np.pi * rr / n, th / 2), (0, 0, 0), rot_z(2 * np.pi * i / n)) +
             np.array([(rr + 0.08) * np.cos(2 * np.pi * i / n), (rr + 0.08) * np.sin(2 * np.pi * i / n), th / 2])
             for i in range(n)]
    return [core] + teeth


@family("arch")
def _arch(r):
    R, t, w = 1.0, r.uniform(0.15, 0.3), r.uniform(0.2, 0.5)
    parts = annulus(8, (R - t,) * 2, (R, R), (-w, w), arc=(0.0, np.pi))
    return [p @ rot_x(np.pi / 2).T for p in parts]


@family("stairs")
def _stairs(r):
    n, d, hgt, w = int(r.integers(2, 5)), r.uniform(0.2, 0.35), r.uniform(0.15, 0.3), r.uniform(0.3, 0.7)
    return [box((d / 2, w, hgt * (i + 1) / 2), (d * i, 0, hgt * (i + 1) / 2)) for i in range(n)]


@family("spring")
def _spring(r):
    turns, R, a = r.uniform(1.5, 2.5), 0.6, r.uniform(0.08, 0.14)
    pitch = r.uniform(3.0, 4.0) * a
    t = np.linspace(0.0, 2 * np.pi * turns, int(10 * turns) + 1)
    path = np.stack([R * np.cos(t), R * np.sin(t), pitch * t / (2 * np.pi)], axis=1)
    return tube(path, a, 8)


@family("bottle_flask")
def _flask(r):
    rb, h = r.uniform(0.6, 0.8), r.uniform(1.0, 1.4)
    rn = rb * r.uniform(0.2, 0.3)
    return [revolve([(rb * 0.9, 0.0), (rb, 0.15 * h), (rn, 0.7 * h)], 16), revolve([(rn, 0.68 * h), (rn, h)], 10)]


@family("handle_bar")
def _handle_bar(r):
    L, rb, hgt = r.uniform(0.8, 1.4), r.uniform(0.06, 0.1), r.uniform(0.3, 0.5)
    return [revolve([(rb, 0.0), (rb, hgt)], 8) + np.array([s * L / 2, 0, 0]) for s in (-1, 1)] + \
        [revolve([(rb, -L / 2 - rb), (rb, L / 2 + rb)], 8) @ rot_y(np.pi / 2).T + np.array([0, 0, hgt])]
