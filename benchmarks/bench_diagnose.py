"""Hit rate of the diagnosis over a sweep of seeds: hidden causes of real-rover size.

Each trial draws a hidden cause (or two, or none) with a random magnitude at the scale real
rovers show, simulates image measurements of MER-1 IDD placements (tests/diagnose_scenes.py:
true projection plus Gaussian noise), diagnoses them and scores the result as the tests do:
the top finding (or its confounded group) names the cause, the estimate lies within 3 standard
errors and 15 % of the truth, the onset within 5 % of the sol range, the gain is positive; a
null trial must give no finding and an ``unexplained`` verdict that is not significant. A
driven trial hides a cause that follows a pose factor (a right camera turning with temperature,
a joint encoder's scale error, a compliance that follows the rover's pitch; the mission's
climate: temperature follows the season and the time of day): the top finding (or its
confounded group) must name the cause and its factor, its per-unit rate within 3 standard
errors and 15 %, with a positive gain. An "outside" trial hides an effect no form describes (a
right camera jumping back and forth, a joint offset swinging as a sine): ``unexplained`` must
be significant (and no finding of negative gain is reported). A pair trial must give both
causes in order of strength (the
shift each alone makes on the measured poses), each checked so against the finding of its rank
("named": both among the findings, in any order).

    .venv/bin/python benchmarks/bench_diagnose.py --seeds 20 --poses 200
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from kvres_core.diagnosis.causes import Cause
from kvres_core.diagnosis.diagnose import Finding, diagnose
from kvres_core.io.dataset import ModelSet
from kvres_core.sim import Effect
from tests.diagnose_scenes import (
    DRIVEN_KINDS,
    OUTSIDE_KINDS,
    _rig,
    draw_driven,
    draw_outside,
    effect_strength,
    make_scene,
    score_driven,
)

NOMINAL_COMPLIANCE = {2: 6.13e-4, 3: 2.491e-3}


def _direction(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return np.asarray(v / np.linalg.norm(v))


def draw(kind: str, rng: np.random.Generator, timing: str) -> Effect:
    """A random effect of ``kind`` at real-rover size, constant, with an onset, or drifting."""
    sign = float(rng.choice([-1.0, 1.0]))
    if kind == "camera_rotation":
        params: tuple[tuple[str, str | int], ...] = (
            ("camera", str(rng.choice(["left", "right", "head"]))),
        )
        value = tuple(_direction(rng) * np.radians(rng.uniform(0.1, 0.5)))
    elif kind == "joint_offset":
        params = (("joint", int(rng.integers(1, 6))),)
        value = (sign * rng.uniform(1e-3, 5e-3),)
    elif kind == "joint_compliance":
        joint = int(rng.choice([2, 3]))
        params = (("joint", joint),)
        value = (sign * rng.uniform(0.3, 1.0) * NOMINAL_COMPLIANCE[joint],)
    elif kind == "tool_offset":
        params = (("fiducial", "mbcp"),)
        value = tuple(_direction(rng) * rng.uniform(2e-3, 5e-3))
    else:
        params = (("joint", int(rng.integers(1, 6))), ("term", str(rng.choice(["a", "d"]))))
        value = (sign * rng.uniform(1e-3, 3e-3),)
    fvalue = tuple(float(v) for v in value)
    if timing == "onset":
        return Effect(kind, params, fvalue, onset_sol=int(rng.integers(150, 751)))
    if timing == "drift":
        zero = tuple(0.0 for _ in fvalue)
        return Effect(kind, params, zero, drift_per_sol=tuple(v / 900.0 for v in fvalue))
    return Effect(kind, params, fvalue)


def score(finding: Finding, effect: Effect) -> dict[str, bool]:
    target = Cause(effect.cause, effect.params)
    named = target in finding.names()
    out = {"named": named, "estimate": False, "onset": True, "gain": finding.gain > 0.0}
    if not named:
        return out
    if finding.cause == target:
        est, se = finding.estimate, finding.stderr
        truth = np.asarray(effect.estimate)
        if effect.drift_per_sol is not None and finding.drift_per_sol is not None:
            est, se = finding.drift_per_sol, finding.drift_stderr
            truth = np.asarray(effect.drift_per_sol)
        ok_rel = np.linalg.norm(est - truth) <= 0.15 * np.linalg.norm(truth)
        ok_se = se is not None and bool(np.all(np.abs(est - truth) <= 3.0 * se))
        out["estimate"] = bool(ok_rel and ok_se)
    else:
        est = {c.cause: c.estimate for c in finding.confounded_with}[target]
        truth = np.asarray(effect.estimate)
        out["estimate"] = bool(np.linalg.norm(est - truth) <= 0.15 * np.linalg.norm(truth))
    if effect.onset_sol is not None:
        out["onset"] = (
            finding.onset_sol is not None and abs(finding.onset_sol - effect.onset_sol) <= 45
        )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10, help="trials per scenario")
    parser.add_argument("--poses", type=int, default=200)
    parser.add_argument("--noise-px", type=float, default=0.2)
    parser.add_argument(
        "--normal-deg", type=float, default=None,
        help="measured plate normals of this error per tilt component as observations too",
    )  # fmt: skip
    parser.add_argument(
        "--only", default="", help="comma-separated scenario prefixes (default: all)"
    )
    args = parser.parse_args()
    kinds = ["camera_rotation", "joint_offset", "joint_compliance", "tool_offset", "link_length"]
    scenarios = [(k, t) for k in kinds for t in ("constant", "onset", "drift")]
    scenarios += [("pair", "constant"), ("null", "constant")]
    scenarios += [("driven", name) for name in DRIVEN_KINDS]
    scenarios += [("outside", name) for name in OUTSIDE_KINDS]
    scenarios += [("null", "mission")]
    prefixes = [p for p in args.only.split(",") if p]
    tally: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    p_values: dict[str, list[float]] = defaultdict(list)
    start = time.perf_counter()
    for s_index, (kind, timing) in enumerate(scenarios):
        name = f"{kind}/{timing}" if kind not in ("pair", "null") else kind
        name = timing if kind in ("driven", "outside") else name
        name = "null/mission" if (kind, timing) == ("null", "mission") else name
        if prefixes and not any(name.startswith(p) for p in prefixes):
            continue
        climate = "mission" if kind in ("driven", "outside") or timing == "mission" else "random"
        for seed in range(args.seeds):
            rng = np.random.default_rng(1000 * s_index + seed)
            if kind == "null":
                effects: list[Effect] = []
            elif kind == "driven":
                effects = [draw_driven(timing, rng, pitch_sd_rad=0.08 / np.sqrt(3.0))]
            elif kind == "outside":
                effects = [draw_outside(timing, rng)]
            elif kind == "pair":
                a, b = rng.choice(len(kinds), size=2, replace=False)
                effects = [draw(kinds[a], rng, "constant"), draw(kinds[b], rng, "constant")]
            else:
                effects = [draw(kind, rng, timing)]
            scene = make_scene(
                effects, seed=seed + 7919 * s_index, n_poses=args.poses, pose_seed=seed % 4,
                noise_px=args.noise_px, climate=climate, normal_stderr_deg=args.normal_deg,
            )  # fmt: skip
            w = scene.nominal
            assert w.left is not None and w.right is not None
            result = diagnose(
                scene.measurements, arm=w.arm, fiducials=_rig().fiducials,
                model_set=ModelSet("atlo", w.left, w.right), seed=seed,
                noise_ratio=1.0,  # the scenes' noise is independent between the two images
            )  # fmt: skip
            row = tally[name]
            row["trials"] += 1
            flagged = result.unexplained is not None and result.unexplained.significant
            if result.unexplained is not None:
                p_values[name].append(result.unexplained.p_value)
            if kind == "null":
                row["named"] += int(not result.findings)
                row["unexpl"] += int(not flagged)
                row["hit"] += int(not result.findings and not flagged)
                continue
            if kind == "outside":
                row["unexpl"] += int(flagged)
                row["gain"] += int(all(f.gain > 0 for f in result.findings))
                row["hit"] += int(flagged and all(f.gain > 0 for f in result.findings))
                continue
            if not result.findings:
                continue
            if kind == "driven":
                checks = score_driven(result.findings[0], effects[0])
                for k in ("named", "estimate", "gain"):
                    row[k] += int(checks[k])
                row["onset"] += int(checks["named"])
                row["hit"] += int(checks["named"] and checks["estimate"] and checks["gain"])
                continue
            if kind == "pair":
                # as the test: the i-th strongest effect is the i-th finding, checked in full
                found = [any(score(f, e)["named"] for f in result.findings) for e in effects]
                order = sorted(effects, key=lambda e: -effect_strength(w, scene.measurements, e))
                pair = [
                    score(result.findings[i], e) if i < len(result.findings) else {}
                    for i, e in enumerate(order)
                ]
                row["named"] += int(all(found))
                for k in ("estimate", "onset", "gain"):
                    row[k] += int(all(c.get(k, False) for c in pair))
                row["hit"] += int(all(c and all(c.values()) for c in pair))
                continue
            checks = score(result.findings[0], effects[0])
            row["named"] += int(checks["named"])
            row["estimate"] += int(checks["estimate"])
            row["onset"] += int(checks["named"] and checks["onset"])
            row["gain"] += int(checks["gain"])
            row["hit"] += int(all(checks.values()))
    elapsed = time.perf_counter() - start
    normals = "" if args.normal_deg is None else f", normals of {args.normal_deg} deg"
    print(
        f"diagnosis hit rate, {args.seeds} seeds x {args.poses} poses, {args.noise_px} px noise"
        + normals
    )
    print(f"{'scenario':36s} {'trials':>6s} {'named':>6s} {'estim.':>6s} {'onset':>6s} "
          f"{'gain':>6s} {'unexpl':>6s} {'hit':>6s} {'med. p':>8s} {'max p':>8s}")  # fmt: skip
    nan = float("nan")
    for name, row in tally.items():
        t = row["trials"]
        cells = [row.get(k, 0) / t for k in ("named", "estimate", "onset", "gain")]
        cells += [nan, row["hit"] / t]
        if name.startswith("null"):
            cells = [row["named"] / t, nan, nan, nan, row["unexpl"] / t, row["hit"] / t]
        elif name in OUTSIDE_KINDS:
            cells = [nan, nan, nan, row["gain"] / t, row["unexpl"] / t, row["hit"] / t]
        ps = [p for p in p_values[name] if np.isfinite(p)]
        quantiles = f" {np.median(ps):8.2g} {max(ps):8.2g}" if ps else ""
        print(f"{name:36s} {t:6d} " + " ".join(f"{c:6.2f}" for c in cells) + quantiles)
    nulls = [row for name, row in tally.items() if name.startswith("null")]
    n_null = sum(r["trials"] for r in nulls)
    print(
        f"null: 'named' = share with no finding, 'unexpl' = share not flagged unexplained, "
        f"'hit' = both ({sum(r['hit'] for r in nulls)} of {n_null} null trials); driven: "
        "'named' = cause and factor, 'estim.' = per-unit rate; outside: 'gain' = no finding "
        f"of gain <= 0, 'unexpl' = flagged unexplained; med. p and max p = median and largest "
        f"p-value of the unexplained test; {elapsed:.0f} s in all"
    )
    null_p = [p for name, ps in p_values.items() if name.startswith("null") for p in ps]
    if null_p:
        below = [sum(p < level for p in null_p) for level in (0.01, 0.05, 0.1)]
        print(
            f"null p-values of the unexplained test (~uniform when calibrated; Bonferroni over two "
            f"tests makes them conservative): below 0.01 / 0.05 / 0.1 in {below[0]} / {below[1]} / "
            f"{below[2]} of {len(null_p)}"
        )


if __name__ == "__main__":
    main()
