#!/usr/bin/env python3
"""Benchmark of the 100 Hz low-level layer; every row is compared with a baseline measured in the
same run (this machine is noisy: read ratios, not absolute numbers).

Rows: one full control tick of LowLevelController (KF predict + INS speed/accel updates, RTK at
10 Hz, pedal controller, pure pursuit) against the 10 ms tick budget; the same tick paced at
100 Hz as a loop runs it, waiting by sleeping or by spinning, against back to back (what this VM's
caches cost a body that runs every 10 ms: on this machine 2-4x, sleeping or spinning alike, so it
is not the idle state; `--paced-ticks`); pure pursuit with the
windowed nearest-waypoint search against a full-map search every call; pedal-map evaluation
(Horner on floats) against numpy's polyval2d; calibration order selection with per-fold Gram
matrices against refitting every fold with lstsq.

    /work/main/.venv/bin/python tools/bench_lowlevel.py [--ticks 5000]
"""

from __future__ import annotations

import argparse
import math
import random
import time

import numpy as np

from vilrt.control.calibration import CalibrationParams, _design, _normalise, fit_surface
from vilrt.control.lowlevel_controller import LowLevelController, LowLevelParams
from vilrt.control.pedal_map import PedalMapParams, PolySurface, PolySurfaceParams
from vilrt.control.pure_pursuit import PurePursuit, PurePursuitParams
from vilrt.formatting import doc_summary
from vilrt.track import Track, TrackParams


def stats_us(samples_s: list[float]) -> tuple[float, float, float]:
    a = np.sort(np.asarray(samples_s)) * 1e6
    return float(np.percentile(a, 50)), float(np.percentile(a, 99)), float(a[-1])


def time_calls(fn, args_list) -> list[float]:
    out = []
    clock = time.perf_counter
    for args in args_list:
        t0 = clock()
        fn(*args)
        out.append(clock() - t0)
    return out


def demo_surface(order_v: int = 5, order_a: int = 3) -> PolySurfaceParams:
    rng = np.random.default_rng(0)
    n = (order_v + 1) * (order_a + 1)
    return PolySurfaceParams(order_v, order_a, 0.0, 25.0, -3.0, 2.0, tuple(rng.normal(0, 0.1, n)))


def bench_tick(track: Track, ticks: int, period_s: float = 0.0, spin: bool = False):
    """`ticks` ticks back to back, or one every `period_s` (waiting by `time.sleep` or spinning)."""
    surf = demo_surface()
    coast = PolySurfaceParams(1, 0, 0.0, 25.0, -1.0, 1.0, (-0.2, -0.2))
    maps = PedalMapParams(vehicle="bench", v_idle_mps=2.0, coast=coast, accelerator=surf,
                          brake=surf, low_speed=surf)
    ll = LowLevelController(LowLevelParams(), maps, track)
    rng = random.Random(0)
    samples = []
    clock = time.perf_counter
    v = 15.0
    deadline = clock()
    for k in range(ticks):
        if period_s:
            deadline += period_s
            if spin:
                while clock() < deadline:
                    pass
            else:
                time.sleep(max(0.0, deadline - clock()))
        t = k * 0.01
        s = 200.0 + v * t
        x, y, h = track.position(s)
        t0 = clock()
        ll.on_ins(t, v + rng.gauss(0, 0.03), rng.gauss(0, 0.1), h)
        if k % 10 == 0:
            ll.on_rtk(t, x, y)
        ll.step(t, 0.3)
        samples.append(clock() - t0)
    return samples


def bench_pure_pursuit(track: Track, n: int):
    pp = PurePursuit(PurePursuitParams(), track.x_m, track.y_m)
    poses = [track.position(100.0 + 0.2 * k) for k in range(n)]
    args = [(x, y + 0.3, h, 15.0) for x, y, h in poses]
    windowed = time_calls(pp.step, args)

    def full_search(x, y, h, v):
        pp.reset()  # forget the index: every call searches the whole map
        pp.step(x, y, h, v)

    return windowed, time_calls(full_search, args)


def bench_surface(n: int):
    p = demo_surface()
    surf = PolySurface(p)
    rng = random.Random(1)
    args = [(rng.uniform(0, 25), rng.uniform(-3, 2)) for _ in range(n)]
    coef = np.array(p.coefficients).reshape(p.order_v + 1, p.order_a + 1)

    def numpy_eval(v, a):
        vn = min(max((v - 12.5) / 12.5, -1.0), 1.0)
        an = min(max((a + 0.5) / 2.5, -1.0), 1.0)
        return float(np.polynomial.polynomial.polyval2d(vn, an, coef))

    for (v, a) in args[:50]:
        assert abs(surf(v, a) - numpy_eval(v, a)) < 1e-9  # same function
    return time_calls(surf, args), time_calls(numpy_eval, args)


def refit_cv(v, a, target, groups, max_order, folds):
    """Baseline order selection: refit every candidate on every training split with lstsq."""
    vn, an = _normalise(v, v.min(), v.max()), _normalise(a, a.min(), a.max())
    fold = np.searchsorted(np.unique(groups), groups) % folds
    best = None
    for ov in range(1, max_order + 1):
        for oa in range(1, max_order + 1):
            X = _design(vn, an, ov, oa)
            sq = 0.0
            for k in range(folds):
                test = fold == k
                coef = np.linalg.lstsq(X[~test], target[~test], rcond=None)[0]
                sq += float(np.sum((X[test] @ coef - target[test]) ** 2))
            cv = math.sqrt(sq / v.size)
            if best is None or cv < best[0]:
                best = (cv, ov, oa)
    return best


def bench_fit(repeats: int = 3):
    rng = np.random.default_rng(2)
    n = 9000
    v, a = rng.uniform(0, 25, n), rng.uniform(-3, 2, n)
    groups = rng.integers(0, 12, n)
    target = 0.1 + 0.02 * v + 0.1 * a + 0.01 * a * a * v / 10 + rng.normal(0, 0.01, n)
    p = CalibrationParams()
    gram = time_calls(lambda: fit_surface("b", v, a, target, groups, p.max_order, p.folds),
                      [()] * repeats)
    refit = time_calls(lambda: refit_cv(v, a, target, groups, p.max_order, p.folds), [()] * repeats)
    _, rep = fit_surface("b", v, a, target, groups, p.max_order, p.folds)
    best = refit_cv(v, a, target, groups, p.max_order, p.folds)
    assert (rep.order_v, rep.order_a) == best[1:], "both selections must agree"
    return gram, refit


def main() -> int:
    ap = argparse.ArgumentParser(description=doc_summary(__doc__))
    ap.add_argument("--ticks", type=int, default=5000, help="calls of each back-to-back row (default %(default)s)")
    ap.add_argument("--paced-ticks", type=int, default=1000, help="ticks of each paced row (10 ms each)")
    args = ap.parse_args()
    track = Track.from_params(TrackParams())
    rows = []
    tick = bench_tick(track, args.ticks)
    rows.append(("full 100 Hz tick (KF+pedal+steer)", stats_us(tick), (1e4, 1e4, 1e4),
                 "10 ms tick budget"))
    for spin in (False, True):
        paced = bench_tick(track, args.paced_ticks, period_s=0.01, spin=spin)
        rows.append((f"the tick every 10 ms, {'spinning' if spin else 'sleeping'}", stats_us(paced),
                     stats_us(tick), "back to back"))
    windowed, full = bench_pure_pursuit(track, args.ticks)
    rows.append(("pure pursuit, local index descent", stats_us(windowed), stats_us(full),
                 "full-map search"))
    horner, polyval = bench_surface(args.ticks)
    rows.append(("pedal surface eval (5x3), Horner", stats_us(horner), stats_us(polyval),
                 "numpy polyval2d"))
    gram, refit = bench_fit()
    rows.append(("order selection 36 cand. x 5 folds", stats_us(gram), stats_us(refit),
                 "refit lstsq per fold"))
    print(f"{'case':<38} {'p50 us':>10} {'p99 us':>10} {'max us':>10} | {'baseline':<22} "
          f"{'p50 us':>10} {'p99 us':>10} {'p50 ratio':>9}")
    for name, (p50, p99, mx), (b50, b99, _), base in rows:
        print(f"{name:<38} {p50:>10.1f} {p99:>10.1f} {mx:>10.1f} | {base:<22} {b50:>10.1f} "
              f"{b99:>10.1f} {b50 / p50:>8.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
