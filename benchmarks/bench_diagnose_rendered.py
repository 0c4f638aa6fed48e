"""Hit rate of the diagnosis through rendered images, the detector and the shipped acceptance.

Each trial draws a hidden cause of the vocabulary (or two, or none) at a random real-rover
magnitude (a camera turned by 0.1-0.5 degrees or shifted by 1-3 mm, a joint offset of 1-5 mrad,
a compliance off by 30-100 %, a tool offset of 2-5 mm, a link term off by 1-3 mm, the rover
base turned by 0.1-0.5 degrees or shifted by 2-5 mm), constant, from an onset sol or drifting;
renders a small full-resolution mission with it (:func:`kvres_core.sim.simulate`, no landing
shift, a few shadows and low-contrast plates), runs the pipeline with the primary model set
and the shipped acceptance rule, diagnoses the accepted detections
(:func:`kvres_core.diagnosis.results.diagnose_results`) and scores the result as the tests do:
the top finding (or its confounded group) names the cause, the estimate lies within 3 standard
errors and 15 % of the truth, the onset within 5 % of the sol range, the gain is positive; a
null trial must give no finding (its failures are the false discoveries). A pair trial must
give both causes, in order of strength (the shift each alone makes on the measured poses),
each checked so against the finding of its rank; its row shows the worse of the two errors and
the cumulative gain of the second finding.

Trials run in worker processes (one trial per process, each renders and detects serially).
One seed of the 15 scenarios (60 poses each, 2 workers) took 6 to 14 minutes on two cores
shared with other work; the default of 2 seeds takes about 12 to 30::

    .venv/bin/python benchmarks/bench_diagnose_rendered.py --seeds 2 --poses 60 --workers 2
    .venv/bin/python benchmarks/bench_diagnose_rendered.py --scenarios joint_offset/onset,null
    .venv/bin/python benchmarks/bench_diagnose_rendered.py --scenarios null --save KEPT
    .venv/bin/python benchmarks/bench_diagnose_rendered.py --replay KEPT   # diagnose them again

``--save`` keeps each trial's accepted detections (with the truth), so that a change of the
diagnosis can be judged again on the same rendered missions without rendering them.

Driven trials (a right camera turning with temperature, a joint encoder's scale error, a
compliance that follows the rover's pitch) are scored on the per-unit rate; "outside" trials
(a camera jumping back and forth, a periodic joint offset) must be flagged ``unexplained``
with no finding of negative gain; null trials must give no finding and nothing unexplained.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import pickle
import shutil
import sys
import tempfile
import time
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from kvres_core.diagnosis.causes import Cause
from kvres_core.diagnosis.diagnose import diagnose
from kvres_core.diagnosis.findings import Finding
from kvres_core.diagnosis.results import DatasetDiagnosis, diagnose_results
from kvres_core.io.dataset import read_dataset
from kvres_core.pipeline import process_dataset
from kvres_core.sim import Effect, NuisanceRates, mer_rig, simulate
from tests.diagnose_scenes import draw_driven, draw_outside, effect_strength, score_driven

#: (scenario name, cause, timing); "pair" draws two different single causes, "null" none
SCENARIOS: tuple[tuple[str, str, str], ...] = (
    ("camera_rotation(right)/onset", "camera_rotation:right", "onset"),
    ("camera_rotation(left)", "camera_rotation:left", "constant"),
    ("camera_rotation(head)/drift", "camera_rotation:head", "drift"),
    ("camera_translation", "camera_translation", "constant"),
    ("joint_offset/onset", "joint_offset", "onset"),
    ("joint_offset/drift", "joint_offset", "drift"),
    ("joint_compliance", "joint_compliance", "constant"),
    ("link_length", "link_length", "constant"),
    ("tool_offset/onset", "tool_offset", "onset"),
    ("tool_offset", "tool_offset", "constant"),
    ("base_rotation", "base_rotation", "constant"),
    ("base_translation", "base_translation", "constant"),
    ("pair", "pair", "constant"),
    ("null", "null", "constant"),
    ("null#2", "null", "constant"),
    ("camera_rotation(right)/temperature", "driven", "camera_rotation(right)/temperature"),
    ("joint_offset/scale", "driven", "joint_offset/scale"),
    ("joint_compliance/pitch", "driven", "joint_compliance/pitch"),
    ("camera_rotation(right)/flip", "outside", "camera_rotation(right)/flip"),
    ("joint_offset/periodic", "outside", "joint_offset/periodic"),
)
#: single causes a "pair" trial draws from
PAIRABLE = ("camera_rotation:right", "joint_offset", "joint_compliance", "tool_offset")
SOL_MAX = 900
NUISANCES = dataclasses.replace(NuisanceRates.none(), shadow=0.05, low_contrast=0.05)


def _direction(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return np.asarray(v / np.linalg.norm(v))


def draw(kind: str, rng: np.random.Generator, timing: str) -> Effect:
    """A random effect of ``kind`` (``cause`` or ``cause:camera``) at real-rover size."""
    sign = float(rng.choice([-1.0, 1.0]))
    cause, _, camera = kind.partition(":")
    params: tuple[tuple[str, str | int], ...] = ()
    if cause == "camera_rotation":
        params = (("camera", camera),)
        value = tuple(_direction(rng) * math.radians(rng.uniform(0.1, 0.5)))
    elif cause == "camera_translation":
        params = (("camera", camera or str(rng.choice(["left", "right", "head"]))),)
        value = tuple(_direction(rng) * rng.uniform(1e-3, 3e-3))
    elif cause == "joint_offset":
        params = (("joint", int(rng.integers(1, 6))),)
        value = (sign * rng.uniform(1e-3, 5e-3),)
    elif cause == "joint_compliance":
        compliance = mer_rig("merb").arm.compliance_rad_per_nm
        joint = int(rng.choice(np.flatnonzero(compliance > 0.0))) + 1
        params = (("joint", joint),)
        value = (sign * rng.uniform(0.3, 1.0) * float(compliance[joint - 1]),)
    elif cause == "tool_offset":
        params = (("fiducial", "mbcp"),)
        value = tuple(_direction(rng) * rng.uniform(2e-3, 5e-3))
    elif cause == "link_length":
        params = (("joint", int(rng.integers(1, 6))), ("term", str(rng.choice(["a", "d"]))))
        value = (sign * rng.uniform(1e-3, 3e-3),)
    elif cause == "base_rotation":
        value = tuple(_direction(rng) * math.radians(rng.uniform(0.1, 0.5)))
    elif cause == "base_translation":
        value = tuple(_direction(rng) * rng.uniform(2e-3, 5e-3))
    else:
        raise ValueError(f"kind is {kind!r}, expected a cause of the vocabulary")
    fvalue = tuple(float(v) for v in value)
    if timing == "onset":
        return Effect(cause, params, fvalue, onset_sol=int(rng.integers(200, 701)))
    if timing == "drift":
        zero = tuple(0.0 for _ in fvalue)
        return Effect(cause, params, zero, drift_per_sol=tuple(v / SOL_MAX for v in fvalue))
    return Effect(cause, params, fvalue)


def score(finding: Finding, effect: Effect, sols: tuple[float, float]) -> dict[str, Any]:
    """The test's checks of ``finding`` against ``effect``, with the measured errors.

    ``sols`` is the data's (first, last) sol. A drifting effect is judged by the drift (and
    its standard error) when the finding drifts too, else by the finding's value at the last
    sol, which then fails the estimate check (the form is wrong). A finding named only through
    a confounded stand-in is judged by the stand-in's own estimate (15 %, no standard error);
    for a drifting effect that estimate is not comparable, and the check fails.
    """
    target = Cause(effect.cause, effect.params)
    named = target in finding.names()
    out: dict[str, Any] = {
        "named": named,
        "estimate": False,
        "onset": effect.onset_sol is None,
        "gain": finding.gain > 0.0,
        "z": math.nan,
        "rel": math.nan,
        "onset_err": math.nan,
        "gain_value": float(finding.gain),
    }
    if not named:
        return out
    truth = np.asarray(effect.estimate)
    if finding.cause == target and effect.drift_per_sol is None:
        est, se = finding.estimate, finding.stderr
        out["rel"] = float(np.linalg.norm(est - truth) / np.linalg.norm(truth))
        out["z"] = float(np.max(np.abs(est - truth) / np.maximum(se, 1e-300)))
        out["estimate"] = bool(out["rel"] <= 0.15 and out["z"] <= 3.0)
    elif finding.cause == target and finding.drift_per_sol is not None:
        est, se = finding.drift_per_sol, finding.drift_stderr
        truth = np.asarray(effect.drift_per_sol)
        out["rel"] = float(np.linalg.norm(est - truth) / np.linalg.norm(truth))
        if se is not None:
            out["z"] = float(np.max(np.abs(est - truth) / np.maximum(se, 1e-300)))
        out["estimate"] = bool(out["rel"] <= 0.15 and out["z"] <= 3.0)
    elif finding.cause == target:  # a drift found as a constant or a step
        last = sols[1]
        value = finding.value_at(last)[0]
        truth = np.asarray(effect.drift_per_sol) * last
        out["rel"] = float(np.linalg.norm(value - truth) / np.linalg.norm(truth))
    elif effect.drift_per_sol is None:  # named by a confounded stand-in
        est = {c.cause: c.estimate for c in finding.confounded_with}[target]
        out["rel"] = float(np.linalg.norm(est - truth) / np.linalg.norm(truth))
        out["estimate"] = bool(out["rel"] <= 0.15)
    if effect.onset_sol is not None and finding.onset_sol is not None:
        out["onset_err"] = float(abs(finding.onset_sol - effect.onset_sol))
        out["onset"] = bool(out["onset_err"] <= 0.05 * (sols[1] - sols[0]))
    return out


def trial(
    scenario: str,
    kind: str,
    timing: str,
    seed: int,
    n_poses: int,
    s_index: int,
    save: str = "",
) -> dict[str, Any]:
    """Render, detect, accept and diagnose one mission; the scores of its top finding."""
    rng = np.random.default_rng([s_index, seed])
    if kind == "null":
        effects: list[Effect] = []
    elif kind == "driven":
        effects = [draw_driven(timing, rng, pitch_sd_rad=0.04)]
    elif kind == "outside":
        effects = [draw_outside(timing, rng)]
    elif kind == "pair":
        a, b = rng.choice(len(PAIRABLE), size=2, replace=False)
        effects = [draw(PAIRABLE[a], rng, "constant"), draw(PAIRABLE[b], rng, "constant")]
    else:
        effects = [draw(kind, rng, timing)]
    start = time.perf_counter()
    root = Path(tempfile.mkdtemp(prefix="kvres-bench-"))
    try:
        simulate(
            "mission",
            seed=10007 * s_index + seed,
            out_dir=root / "mission",
            n_poses=n_poses,
            effects=effects,
            resolution="full",
            with_landing_shift=False,
            nuisances=NUISANCES,
        )
        dataset = read_dataset(root / "mission")
        results = process_dataset(dataset, model_set_name="atlo", max_workers=1)
        outcome = diagnose_results(dataset, results, model_set="atlo", seed=seed)
        if save:  # the accepted detections, to replay the diagnosis without rendering
            kept = {
                "scenario": scenario,
                "seed": seed,
                "effects": effects,
                "measurements": outcome.measurements,
                "arm": dataset.arm,
                "fiducials": dataset.fiducials,
                "model_set": dataset.model_sets["atlo"],
                "spec_mm": dataset.meta.spec_mm,
                "sols": [p.sol for p in dataset.poses],
            }
            out = Path(save) / f"{scenario.replace('/', '_')}-{seed}.pkl"
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_bytes(pickle.dumps(kept))
    finally:
        shutil.rmtree(root, ignore_errors=True)
    sols = [p.sol for p in dataset.poses]
    return judge(scenario, kind, seed, effects, outcome, sols, time.perf_counter() - start)


def replay(path: Path) -> dict[str, Any]:
    """Diagnose a kept trial's accepted detections again (the current code) and judge it."""
    kept = pickle.loads(path.read_bytes())
    kind = next(k for name, k, _ in SCENARIOS if name == kept["scenario"])
    start = time.perf_counter()
    meas = kept["measurements"]
    result = diagnose(
        meas,
        arm=kept["arm"],
        fiducials=kept["fiducials"],
        model_set=kept["model_set"],
        seed=kept["seed"],
        spec_mm=kept["spec_mm"],
    )
    outcome = DatasetDiagnosis(result, meas, kept["model_set"], kept["fiducials"])
    sols = list(kept.get("sols", meas.sol))
    seconds = time.perf_counter() - start
    return judge(kept["scenario"], kind, kept["seed"], kept["effects"], outcome, sols, seconds)


def judge(
    scenario: str,
    kind: str,
    seed: int,
    effects: list[Effect],
    outcome: DatasetDiagnosis,
    sols: list[float],
    seconds: float,
) -> dict[str, Any]:
    """The scores of a trial's diagnosis (module docs)."""
    d = outcome.diagnosis
    row: dict[str, Any] = {
        "scenario": scenario,
        "seed": seed,
        "effects": [
            (e.cause, e.params, e.estimate, e.onset_sol, e.drift_per_sol, e.driver, e.per_unit)
            for e in effects
        ],
        "accepted": 0 if outcome.measurements is None else outcome.measurements.n,
        "ok": d.ok,
        "findings": [f"{f.cause.label}/{f.driver or f.form}" for f in d.findings],
        "not_confirmed": len(d.not_confirmed),
        "seconds": seconds,
    }
    flagged = d.unexplained is not None and d.unexplained.significant
    row["unexplained"] = flagged
    row["unexplained_p"] = d.unexplained.p_value if d.unexplained is not None else math.nan
    if kind == "null":
        row["hit"] = d.ok and not d.findings and not flagged
        return row
    if kind == "outside":
        row["gain"] = all(f.gain > 0.0 for f in d.findings)
        row["hit"] = d.ok and flagged and row["gain"]
        return row
    if not d.findings:
        row.update(hit=False, named=False)
        return row
    span = (float(min(sols)), float(max(sols)))
    if kind == "driven":
        checks = score_driven(d.findings[0], effects[0])
        row.update(checks)
        row["hit"] = all(checks[k] for k in ("named", "estimate", "gain"))
        return row
    if kind == "pair":
        # as the test: the i-th strongest effect (by the shift it alone makes on the measured
        # poses) is named by the i-th finding, with its estimate, onset and gain
        meas = outcome.measurements
        assert meas is not None  # there are findings
        order = sorted(effects, key=lambda e: -effect_strength(d.nominal, meas, e))
        pair = [
            score(d.findings[i], e, span) if i < len(d.findings) else {"named": False}
            for i, e in enumerate(order)
        ]
        row["named"] = all(any(score(f, e, span)["named"] for f in d.findings) for e in effects)
        for k in ("estimate", "onset", "gain"):
            row[k] = all(c.get(k, False) for c in pair)
        for k in ("z", "rel", "onset_err"):
            finite = [c[k] for c in pair if math.isfinite(c.get(k, math.nan))]
            row[k] = max(finite) if finite else math.nan
        row["gain_value"] = float(d.findings[min(1, len(d.findings) - 1)].gain)
        row["hit"] = all(c.get("named", False) for c in pair) and all(
            row[k] for k in ("estimate", "onset", "gain")
        )
        return row
    checks = score(d.findings[0], effects[0], span)
    row.update(checks)
    row["hit"] = all(checks[k] for k in ("named", "estimate", "onset", "gain"))
    return row


def _checks(row: dict[str, Any]) -> str:
    """The failed checks of a trial and its errors, for ``--verbose``."""
    failed = [k for k in ("named", "estimate", "onset", "gain") if k in row and not row[k]]
    errors = ", ".join(
        f"{k}={row[k]:.3g}"
        for k in ("z", "rel", "onset_err")
        if math.isfinite(row.get(k, math.nan))
    )
    flagged = f"unexplained={row.get('unexplained')} (p={row.get('unexplained_p', math.nan):.3g})"
    return f"[failed: {' '.join(failed) or 'none'}; {errors}; {flagged}]"


def _median(values: list[float]) -> float:
    finite = [v for v in values if math.isfinite(v)]
    return float(np.median(finite)) if finite else math.nan


def _cell(value: float, fmt: str) -> str:
    return f"{value:{fmt}}" if math.isfinite(value) else "-".rjust(len(f"{0.0:{fmt}}"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=2, help="trials per scenario")
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--poses", type=int, default=60, help="poses per mission")
    parser.add_argument("--workers", type=int, default=2, help="trials run in parallel")
    parser.add_argument(
        "--scenarios", default="", help="comma-separated scenario names (default: all)"
    )
    parser.add_argument("--verbose", action="store_true", help="print every trial")
    parser.add_argument(
        "--save", default="", help="directory to keep each trial's accepted detections in"
    )
    parser.add_argument(
        "--replay",
        default="",
        help="diagnose the trials kept in this directory (--save) again instead of rendering",
    )
    args = parser.parse_args()
    chosen = [s for s in args.scenarios.split(",") if s]
    unknown = sorted(set(chosen) - {name for name, _, _ in SCENARIOS})
    if unknown:
        parser.error(f"unknown scenario {unknown[0]!r}")
    jobs = [
        (name, kind, timing, seed, args.poses, s_index, args.save)
        for s_index, (name, kind, timing) in enumerate(SCENARIOS)
        if not chosen or name in chosen
        for seed in range(args.first_seed, args.first_seed + args.seeds)
    ]
    start = time.perf_counter()
    rows: dict[str, list[dict[str, Any]]] = defaultdict(list)
    if args.replay:
        kept = sorted(Path(args.replay).glob("*.pkl"))
        names = {name.replace("/", "_"): name for name, _, _ in SCENARIOS}
        kept = [p for p in kept if not chosen or names.get(p.stem.rsplit("-", 1)[0]) in chosen]
        outcomes = map(replay, kept)
    else:
        pool = ProcessPoolExecutor(max_workers=args.workers)
        outcomes = pool.map(trial, *zip(*jobs, strict=True))
    for row in outcomes:
        rows[row["scenario"]].append(row)
        if args.verbose:
            print(
                f"{row['scenario']} seed {row['seed']}: hit={row['hit']} "
                f"findings={row['findings']} checks={_checks(row)} "
                f"truth={row['effects']} ({row['seconds']:.0f} s)",
                flush=True,
            )
    if not args.replay:
        pool.shutdown()
    elapsed = time.perf_counter() - start
    if args.replay:
        print(f"diagnosis of the rendered trials kept in {args.replay}, diagnosed again")
    else:
        print(
            f"diagnosis through rendered images: {args.seeds} seed(s) x {args.poses} "
            f"full-resolution poses per scenario, {args.workers} workers"
        )
    print(
        f"{'scenario':30s} {'trials':>6s} {'hits':>5s} {'named':>5s} {'|err|/se':>8s} "
        f"{'rel.err':>7s} {'onset±':>6s} {'gain':>6s} {'accept':>6s} {'unexpl':>6s}"
    )
    nulls: list[dict[str, Any]] = []
    for name, _, _ in SCENARIOS:
        group = rows.get(name, [])
        if not group:
            continue
        if name.startswith("null"):
            nulls += group
        hits = sum(bool(r["hit"]) for r in group)
        named = sum(bool(r.get("named", False)) for r in group)
        cells = [
            _cell(_median([r.get("z", math.nan) for r in group]), "8.2f"),
            _cell(_median([r.get("rel", math.nan) for r in group]), "7.3f"),
            _cell(_median([r.get("onset_err", math.nan) for r in group]), "6.0f"),
            _cell(_median([r.get("gain_value", math.nan) for r in group]), "6.2f"),
            _cell(_median([float(r["accepted"]) for r in group]), "6.0f"),
            f"{sum(bool(r.get('unexplained')) for r in group):6d}",
        ]
        named_text = "-" if name.startswith("null") else str(named)
        print(f"{name:30s} {len(group):6d} {hits:5d} {named_text:>5s} " + " ".join(cells))
    if nulls:
        false = sum(not r["hit"] for r in nulls)
        found = sum(bool(r["findings"]) for r in nulls)
        flagged = sum(bool(r["unexplained"]) for r in nulls)
        print(
            f"null missions: {len(nulls) - false} of {len(nulls)} clean; {found} with a finding, "
            f"{flagged} flagged unexplained (false-discovery rate {false / len(nulls):.2f})"
        )
        p_values = sorted(r["unexplained_p"] for r in nulls)
        print("their unexplained p-values: " + " ".join(f"{p:.2g}" for p in p_values))
    print(
        "medians over trials: |err|/se = largest component error in standard errors, rel.err ="
        " |estimate - truth| / |truth| (driven: of the per-unit rate), onset± in sols, gain of"
        " the top finding, accept = accepted detections, unexpl = trials flagged unexplained"
        f" (outside every form: must be all); {elapsed:.0f} s in all"
    )


if __name__ == "__main__":
    main()
