"""Seeded road generator: a centreline of straights and arcs, its lanes, junctions and roadside props.

A road is one carriageway along a centreline sampled every ``ds`` metres. Lateral offsets ``d`` are
measured to the left of the centreline (the driving direction is increasing ``s``); the centreline is
the line between the forward lanes (right, ``d < 0``) and the oncoming lanes (left, ``d > 0``). Lanes
are indexed by increasing ``d``: lane 0 is the rightmost forward lane. Beyond the outer lanes run
parking strips, kerbs, pavements and then buildings.

The heading never leaves +-``max_heading_deg`` of the start heading, so the road is the graph of a
function of x and never loops back onto itself: props placed off one stretch of road cannot land on
another. Junctions are side streets crossing straights at right angles (surface, crossings and gaps
in kerbs and buildings; no traffic turns into them). Everything is drawn from one seed.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class RoadSpec:
    """Cross-section and generator settings. Lengths in metres, angles in degrees."""

    lanes_forward: int = 2
    lanes_backward: int = 1
    lane_width: float = 3.5
    parking_width: float = 2.4        # parking strip beside each outer lane (parked cars stand there)
    kerb_width: float = 0.3
    kerb_height: float = 0.15
    sidewalk_width: float = 3.0
    route_length: float = 150.0       # what the ego has to drive (route_completion = 1 at its end)
    lead_in: float = 20.0             # road behind the ego's start
    lead_out: float = 60.0            # road after the route's end: the sensors see road, traffic has room
    curves: bool = True
    min_radius: float = 35.0
    max_radius: float = 90.0
    max_turn_deg: float = 75.0        # per curve
    max_heading_deg: float = 80.0     # cumulative, from the start heading
    junctions: bool = True
    junction_prob: float = 0.6        # per straight long enough to hold one
    side_street_width: float = 7.0
    crosswalk_prob: float = 0.5       # a mid-block crossing on a straight without a junction
    parked_cars: bool = True
    ds: float = 1.0

    @property
    def length(self) -> float:
        return self.lead_in + self.route_length + self.lead_out

    @property
    def lane_d(self) -> np.ndarray:
        """Centre offset of each lane, by increasing d (lane 0 = rightmost forward lane)."""
        w, nf, nb = self.lane_width, self.lanes_forward, self.lanes_backward
        return np.array([-(nf - i - 0.5) * w for i in range(nf)] + [(j + 0.5) * w for j in range(nb)])

    @property
    def lane_dir(self) -> np.ndarray:
        """+1 for lanes driven along increasing s, -1 for oncoming lanes."""
        return np.array([1] * self.lanes_forward + [-1] * self.lanes_backward, dtype=np.int64)

    @property
    def edge_right(self) -> float:
        """d of the right kerb's road-side face (the carriageway's right edge)."""
        return -(self.lanes_forward * self.lane_width + self.parking_width)

    @property
    def edge_left(self) -> float:
        return self.lanes_backward * self.lane_width + self.parking_width


@dataclass
class Props:
    """Roadside objects in road coordinates; ``side`` is -1 (right) or +1 (left)."""

    buildings: np.ndarray = field(default_factory=lambda: np.zeros((0, 7)))  # s, side, d, length, depth, height, tint
    trees: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))      # s, d, scale
    poles: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))      # s, d
    parked: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))     # s, d, tint


@dataclass
class Road:
    spec: RoadSpec
    seed: int
    s: np.ndarray             # (K,) arc length of the samples
    xy: np.ndarray            # (K, 2)
    heading: np.ndarray       # (K,) unwrapped, radians
    curvature: np.ndarray     # (K,) 1/m, positive = turning left
    junctions: np.ndarray     # (J,) s of each side street's axis
    crosswalks: np.ndarray    # (C,) s of each pedestrian crossing's axis
    props: Props
    start_s: float            # where the ego starts (= spec.lead_in)

    @property
    def length(self) -> float:
        return float(self.s[-1])

    @property
    def route_end_s(self) -> float:
        return self.start_s + self.spec.route_length

    def frenet_to_world(self, s, d) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x, y, heading) of the points at arc length s (clipped to the road) and offset d."""
        s = np.clip(np.asarray(s, dtype=np.float64), 0.0, self.length)
        d = np.asarray(d, dtype=np.float64)
        h = np.interp(s, self.s, self.heading)
        x = np.interp(s, self.s, self.xy[:, 0]) - d * np.sin(h)
        y = np.interp(s, self.s, self.xy[:, 1]) + d * np.cos(h)
        return x, y, h

    def world_to_frenet(self, x: float, y: float) -> tuple[float, float, float]:
        """(s, d, road heading) of the world point (x, y): nearest sample, then projection."""
        dx = x - self.xy[:, 0]
        dy = y - self.xy[:, 1]
        k = int(np.argmin(dx * dx + dy * dy))
        h = self.heading[k]
        c, sn = np.cos(h), np.sin(h)
        along = dx[k] * c + dy[k] * sn
        s = float(np.clip(self.s[k] + along, 0.0, self.length))
        d = float(-dx[k] * sn + dy[k] * c)
        return s, d, float(np.interp(s, self.s, self.heading))

    def in_gap(self, s: np.ndarray, half: float) -> np.ndarray:
        """True where s lies within ``half`` metres of a side street's kerb line or a crossing."""
        s = np.asarray(s, dtype=np.float64)[..., None]
        near_j = np.abs(s - self.junctions) < self.spec.side_street_width / 2 + half   # (..., J), J may be 0
        near_c = np.abs(s - self.crosswalks) < half + 2.0
        return np.any(near_j, axis=-1) | np.any(near_c, axis=-1)


def _pieces(rng: np.random.Generator, spec: RoadSpec) -> list[tuple[float, float]]:
    """(length, curvature) pieces covering the road: a straight start, then straights and arcs."""
    total = spec.length
    pieces = [(float(rng.uniform(30.0, 45.0)) + spec.lead_in, 0.0)]
    heading = 0.0
    max_h = np.deg2rad(spec.max_heading_deg)
    while sum(p[0] for p in pieces) < total:
        if spec.curves and pieces[-1][1] == 0.0 and rng.random() < 0.6:
            radius = float(rng.uniform(spec.min_radius, spec.max_radius))
            turn = float(rng.uniform(np.deg2rad(20.0), np.deg2rad(spec.max_turn_deg)))
            sign = 1.0 if rng.random() < 0.5 else -1.0
            if abs(heading + sign * turn) > max_h:
                sign = -sign
            turn = min(turn, max_h - sign * heading) if sign * heading < max_h else 0.0
            if turn < np.deg2rad(10.0):
                pieces.append((float(rng.uniform(30.0, 70.0)), 0.0))
                continue
            heading += sign * turn
            pieces.append((radius * turn, sign / radius))
        else:
            pieces.append((float(rng.uniform(30.0, 70.0)), 0.0))
    return pieces


def _centreline(pieces: list[tuple[float, float]], spec: RoadSpec):
    total = spec.length
    n = int(np.ceil(total / spec.ds)) + 1
    s = np.linspace(0.0, total, n)
    ends = np.cumsum([p[0] for p in pieces])
    idx = np.minimum(np.searchsorted(ends, s, side="right"), len(pieces) - 1)
    kappa = np.array([p[1] for p in pieces])[idx]
    step = np.diff(s)
    heading = np.concatenate([[0.0], np.cumsum(kappa[:-1] * step)])
    mid = heading[:-1] + 0.5 * kappa[:-1] * step            # midpoint rule: exact enough for ds << radius
    xy = np.zeros((n, 2))
    xy[1:, 0] = np.cumsum(np.cos(mid) * step)
    xy[1:, 1] = np.cumsum(np.sin(mid) * step)
    starts = np.concatenate([[0.0], ends[:-1]])
    return s, xy, heading, kappa, starts, ends


def _clear_of_road(road: Road, corners_xy: np.ndarray, min_d: np.ndarray) -> np.ndarray:
    """(M,) True where every corner (M, 4, 2) lies at least ``min_d`` (M,) from the centreline."""
    diff = corners_xy[:, :, None, :] - road.xy[None, None, :, :]
    dist = np.sqrt((diff ** 2).sum(-1)).min(-1)
    return (dist >= np.asarray(min_d)[:, None]).all(-1)


def _props(rng: np.random.Generator, road: Road) -> Props:
    spec = road.spec
    L = road.length
    out = Props()
    rows_b, rows_t, rows_p, rows_c = [], [], [], []
    for side, edge in ((-1, spec.edge_right), (1, spec.edge_left)):
        walk_in = abs(edge) + spec.kerb_width
        walk_out = walk_in + spec.sidewalk_width
        # buildings: a row of blocks behind the pavement with gaps, skipping side streets
        s = float(rng.uniform(0.0, 6.0))
        while s < L:
            length = float(rng.uniform(8.0, 20.0))
            if rng.random() < 0.85 and not road.in_gap(np.array([s, s + length]), 2.0).any() \
                    and not road.in_gap(np.array([s + length / 2]), length / 2 + 2.0)[0]:
                setback = float(rng.uniform(0.0, 2.0))
                depth = float(rng.uniform(8.0, 14.0))
                rows_b.append((s + length / 2, side, side * (walk_out + setback + depth / 2), length, depth,
                               float(rng.uniform(6.0, 22.0)), float(rng.random())))
            s += length + float(rng.uniform(0.5, 6.0))
        # trees and street lights on the pavement's road side, none in crossings
        for s in np.arange(float(rng.uniform(3.0, 10.0)), L, 14.0):
            s_t = s + float(rng.uniform(-3.0, 3.0))
            if rng.random() < 0.7 and not road.in_gap(np.array([s_t]), 3.0)[0]:
                rows_t.append((s_t, side * (walk_in + 0.9), float(rng.uniform(0.8, 1.2))))
        for s in np.arange(float(rng.uniform(0.0, 25.0)), L, 28.0):
            if not road.in_gap(np.array([s]), 2.0)[0]:
                rows_p.append((s, side * (walk_in + 0.4)))
        if spec.parked_cars and spec.parking_width >= 2.0:
            d_park = side * (abs(edge) - spec.parking_width / 2)
            for s in np.arange(float(rng.uniform(0.0, 10.0)), L, 7.0):
                near_start = abs(s - road.start_s) < 12.0
                if rng.random() < 0.3 and not near_start and not road.in_gap(np.array([s]), 5.0)[0]:
                    rows_c.append((s, d_park, float(rng.random())))
    if rows_b:
        b = np.array(rows_b)
        x, y, h = road.frenet_to_world(b[:, 0], b[:, 2])
        c, sn = np.cos(h), np.sin(h)
        hl, hd = b[:, 3:4] / 2, b[:, 4:5] / 2
        ox = np.array([[1, 1, -1, -1]]) * hl
        oy = np.array([[1, -1, 1, -1]]) * hd
        corners = np.stack([x[:, None] + ox * c[:, None] - oy * sn[:, None],
                            y[:, None] + ox * sn[:, None] + oy * c[:, None]], -1)
        edge = np.where(b[:, 1] < 0, abs(spec.edge_right), spec.edge_left)
        min_d = edge + spec.kerb_width + spec.sidewalk_width - 0.5
        out.buildings = b[_clear_of_road(road, corners, min_d)]
    if rows_t:
        out.trees = np.array(rows_t)
    if rows_p:
        out.poles = np.array(rows_p)
    if rows_c:
        out.parked = np.array(rows_c)
    return out


def generate_road(seed: int, spec: RoadSpec | None = None) -> Road:
    """The road of ``seed``: same seed and spec, same road."""
    spec = spec or RoadSpec()
    rng = np.random.default_rng([int(seed), 4])
    pieces = _pieces(rng, spec)
    s, xy, heading, kappa, starts, ends = _centreline(pieces, spec)
    junctions, crosswalks = [], []
    for (length, k), a, b in zip(pieces, starts, ends):
        if k != 0.0 or b > spec.length - 15.0 or length < 36.0:
            continue
        lo, hi = max(a, spec.lead_in + 25.0), b - 12.0
        if hi <= lo:
            continue
        mid = float(rng.uniform(lo, hi))
        if spec.junctions and rng.random() < spec.junction_prob:
            junctions.append(mid)
            crosswalks.append(mid - spec.side_street_width / 2 - 3.0)  # zebra before the junction
        elif rng.random() < spec.crosswalk_prob:
            crosswalks.append(mid)
    road = Road(spec=spec, seed=int(seed), s=s, xy=xy, heading=heading, curvature=kappa,
                junctions=np.array(junctions), crosswalks=np.array(crosswalks), props=Props(),
                start_s=spec.lead_in)
    road.props = _props(rng, road)
    return road


__all__ = ["Props", "Road", "RoadSpec", "generate_road"]
