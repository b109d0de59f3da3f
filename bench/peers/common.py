"""Scenario (b) shared by the peers: rod, tube, drive and shape comparison.

Everything here mirrors `rod_sim::scenarios::wire_in_curved_tube()` and `bench_action(k)`
(crates/rod-sim/src/scenarios.rs) and the `paper` guidewire (assets/devices/paper.toml).
Internal units of the peers are SI (m, kg, s, N); positions exchanged with rod-sim are mm.
"""

import math

import numpy as np

# --- the rod (paper preset guidewire) -------------------------------------------------------
OUTER_DIAMETER_MM = 0.889
EI_N_MM2 = 1.318  # paper preset: E = 43 MPa on the full 0.889 mm section
RADIUS_M = 0.5 * OUTER_DIAMETER_MM * 1e-3
AREA_M2 = math.pi * RADIUS_M**2
SECOND_MOMENT_M4 = math.pi * RADIUS_M**4 / 4.0
YOUNGS_PA = EI_N_MM2 * 1e-6 / SECOND_MOMENT_M4  # = 43 MPa
POISSON = 0.3  # metal wire; only the torsion stiffness of the peers depends on it
SHEAR_PA = YOUNGS_PA / (2.0 * (1.0 + POISSON))
# rod-sim is quasi-static (no mass); the dynamic peers need one: nitinol, 6450 kg/m^3.
DENSITY_KG_M3 = 6450.0
# Tip shape of the paper guidewire: 45 deg planar bend over 10 mm, 2 mm straight distal piece.
TIP_BEND_DEG = 45.0
TIP_BEND_LENGTH_MM = 10.0
TIP_STRAIGHT_MM = 2.0

# --- scenario (b) ---------------------------------------------------------------------------
N_ELEMENTS = 120  # 121 nodes at 2 mm: 240 mm inserted at the start
SPACING_MM = 2.0
START_INSERTION_MM = 240.0
ROD_LENGTH_MM = N_ELEMENTS * SPACING_MM
CONTROL_DT_S = 1.0 / 7.5
FRICTION = 0.1  # rod-sim SimParams::default().friction_coefficient

LEAD_IN_MM = 100.0
BEND_RADIUS_MM = 40.0
BEND_ANGLE_RAD = math.pi / 2.0
LEAD_OUT_MM = 200.0
TUBE_RADIUS_MM = 3.0
# The rod's centerline may go this far from the tube's centerline (rod-sim's r_i).
CLEARANCE_MM = TUBE_RADIUS_MM - 0.5 * OUTER_DIAMETER_MM


def bench_action(k):
    """(translation mm/s, rotation deg/s) of control step k, as rod_sim::scenarios::bench_action."""
    v = 6.0 if (k // 15) % 2 == 0 else -6.0
    return v, 90.0


def proximal_state(t):
    """Insertion (mm) and rotation (rad) of the proximal end at time t (s), integrating the
    piecewise-constant speeds of bench_action continuously (rod-sim steps them in 2 substeps)."""
    k = int(t // CONTROL_DT_S)
    ins = START_INSERTION_MM
    for j in range(k):
        ins += bench_action(j)[0] * CONTROL_DT_S
    v, w = bench_action(k)
    tau = t - k * CONTROL_DT_S
    ins += v * tau
    rot = math.radians(w) * t
    return ins, rot, v, math.radians(w)


def tube_point(s):
    """Centerline point (mm) at arc length s, as rod_sim::CurvedTube::point_at."""
    arc = BEND_RADIUS_MM * BEND_ANGLE_RAD
    c = np.array([BEND_RADIUS_MM, 0.0, LEAD_IN_MM])
    if s <= LEAD_IN_MM:
        return np.array([0.0, 0.0, max(s, 0.0)])
    if s <= LEAD_IN_MM + arc:
        phi = (s - LEAD_IN_MM) / BEND_RADIUS_MM
        return c + BEND_RADIUS_MM * np.array([-math.cos(phi), 0.0, math.sin(phi)])
    th = BEND_ANGLE_RAD
    end = c + BEND_RADIUS_MM * np.array([-math.cos(th), 0.0, math.sin(th)])
    d = min(s - LEAD_IN_MM - arc, LEAD_OUT_MM)
    return end + d * np.array([math.sin(th), 0.0, math.cos(th)])


def tip_rest_turns():
    """Rest turning angle (rad) at each interior node 1..N_ELEMENTS-1 of the unloaded wire
    (straight shaft, 10 mm circular bend of 45 deg, 2 mm straight tip), node i at arc length
    2i mm from the proximal end. The turning at a node is the bend's curvature integrated over
    the node's Voronoi interval (what a polyline sampled from the arc has)."""
    kappa = math.radians(TIP_BEND_DEG) / TIP_BEND_LENGTH_MM
    lo = ROD_LENGTH_MM - TIP_STRAIGHT_MM - TIP_BEND_LENGTH_MM
    hi = ROD_LENGTH_MM - TIP_STRAIGHT_MM
    turns = np.zeros(N_ELEMENTS + 1)
    for i in range(1, N_ELEMENTS):
        s = i * SPACING_MM
        a, b = max(s - 0.5 * SPACING_MM, lo), min(s + 0.5 * SPACING_MM, hi)
        turns[i] = kappa * max(b - a, 0.0)
    return turns


def reference_polyline_mm(normal):
    """Unloaded wire as 121 nodes (mm): straight along +z from the origin, the tip bent towards
    `normal` (unit, perpendicular to z), i.e. towards the frame's first axis at rotation 0."""
    turns = tip_rest_turns()
    t = np.array([0.0, 0.0, 1.0])
    n = np.asarray(normal, float)
    pts = [np.zeros(3)]
    for i in range(N_ELEMENTS):
        if i > 0 and turns[i] > 0.0:
            th = turns[i]
            t, n = math.cos(th) * t + math.sin(th) * n, -math.sin(th) * t + math.cos(th) * n
        pts.append(pts[-1] + SPACING_MM * t)
    return np.array(pts)


def parallel_transport(u, t0, t1):
    """Rotate u by the minimal rotation taking unit t0 to unit t1."""
    c = np.cross(t0, t1)
    s = np.linalg.norm(c)
    d = float(np.dot(t0, t1))
    if s < 1e-14:
        return u.copy()
    k = c / s
    ang = math.atan2(s, d)
    return (
        u * math.cos(ang)
        + np.cross(k, u) * math.sin(ang)
        + k * np.dot(k, u) * (1.0 - math.cos(ang))
    )


def bishop_frames(points, u0):
    """Per-edge (tangent, normal) with the normal parallel-transported from u0 on edge 0."""
    e = np.diff(points, axis=0)
    t = e / np.linalg.norm(e, axis=1)[:, None]
    u = np.asarray(u0, float) - t[0] * np.dot(t[0], u0)
    u /= np.linalg.norm(u)
    us = [u]
    for i in range(1, len(t)):
        u = parallel_transport(u, t[i - 1], t[i])
        u -= t[i] * np.dot(t[i], u)
        u /= np.linalg.norm(u)
        us.append(u)
    return t, np.array(us)


# rod-sim: rotation 0 bends the tip towards -y (anterior), positive rotation turns it towards
# +x = z x (-y), right-handed about the insertion direction +z.
FRAME_U0 = np.array([0.0, -1.0, 0.0])


def resample_from_tip(points, ds=0.5, length=None):
    """Points at arc lengths 0, ds, 2 ds, ... measured from the tip (last point) backwards."""
    p = np.asarray(points, float)[::-1]
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    total = s[-1] if length is None else min(length, s[-1])
    q = np.arange(0.0, total + 1e-9, ds)
    return np.stack([np.interp(q, s, p[:, k]) for k in range(3)], axis=1), q


def shape_difference(ours_mm, peer_mm):
    """Max / mean distance (mm) between two wires compared at equal arc length from the tip
    over their common length, plus the tip distance and the tip-direction angle (deg)."""
    a = np.asarray(ours_mm, float)
    b = np.asarray(peer_mm, float)
    la = np.sum(np.linalg.norm(np.diff(a, axis=0), axis=1))
    lb = np.sum(np.linalg.norm(np.diff(b, axis=0), axis=1))
    length = min(la, lb)
    ra, q = resample_from_tip(a, length=length)
    rb, _ = resample_from_tip(b, length=length)
    n = min(len(ra), len(rb))
    d = np.linalg.norm(ra[:n] - rb[:n], axis=1)
    ta = a[-1] - a[-2]
    tb = b[-1] - b[-2]
    cosang = np.dot(ta, tb) / (np.linalg.norm(ta) * np.linalg.norm(tb))
    return {
        "tip_azimuth_deg": tip_azimuth_deg(b),
        "tip_azimuth_minus_ours_deg": wrap_deg(tip_azimuth_deg(b) - tip_azimuth_deg(a)),
        "compared_length_mm": float(q[n - 1]),
        "max_mm": float(d.max()),
        "mean_mm": float(d.mean()),
        "tip_mm": float(d[0]),
        "tip_direction_deg": float(math.degrees(math.acos(max(-1.0, min(1.0, cosang))))),
    }


def wrap_deg(a):
    return (a + 180.0) % 360.0 - 180.0


def tip_azimuth_deg(points_mm):
    """Where the tip points around the lead-out axis (+x): angle of the tip direction's (y, z)
    component from +y towards +z, deg. The scenario's tip ends in the lead-out, so this reads
    the tip rotation actually transmitted (a lagging twist shows as a difference)."""
    p = np.asarray(points_mm, float)
    t = p[-1] - p[-2]
    return float(math.degrees(math.atan2(t[2], t[1])))


def max_wall_excess_mm(points_mm):
    """Largest distance beyond the clearance of any node from the tube centerline (mm, <= 0 when
    every node is inside)."""
    return float(max(radial_distance_mm(p) for p in points_mm) - CLEARANCE_MM)


def radial_distance_mm(p):
    """Distance (mm) of p from the closest point of the centerline (lead-in, bend, lead-out)."""
    p = np.asarray(p, float)
    best = np.linalg.norm(p - np.array([0.0, 0.0, min(max(p[2], 0.0), LEAD_IN_MM)]))
    c = np.array([BEND_RADIUS_MM, 0.0, LEAD_IN_MM])
    q = p - c
    phi = min(max(math.atan2(q[2], -q[0]), 0.0), BEND_ANGLE_RAD)
    cp = c + BEND_RADIUS_MM * np.array([-math.cos(phi), 0.0, math.sin(phi)])
    best = min(best, np.linalg.norm(p - cp))
    th = BEND_ANGLE_RAD
    a = c + BEND_RADIUS_MM * np.array([-math.cos(th), 0.0, math.sin(th)])
    t = np.array([math.sin(th), 0.0, math.cos(th)])
    u = min(max(float(np.dot(p - a, t)), 0.0), LEAD_OUT_MM)
    return float(min(best, np.linalg.norm(p - (a + u * t))))
