"""Calibration of the lack-of-fit test: nulls not flagged, an effect outside every form flagged.

A detector's view-dependent errors are shared by the two images of a pair and cancel in the
epipolar departure, so the departures see less noise than the held-out residual carries. The
scenes here (tests/diagnose_scenes.py) add such a shared error to the independent one; the
test judges the TRUE model's held-out residual (a null), and a periodic joint offset no form
describes.
"""

from __future__ import annotations

import numpy as np
import pytest

from kvres_core.diagnosis.causes import Cause
from kvres_core.diagnosis.findings import split_train_test
from kvres_core.diagnosis.lack_of_fit import epipolar_noise, lack_of_fit
from kvres_core.sim import Effect, effect_value
from tests.diagnose_scenes import make_scene

NOISE_PX = 0.05
SHARED_PX = 0.05
#: the error variance per coordinate over the independent part the departures see
RATIO = 1.0 + (SHARED_PX / NOISE_PX) ** 2
SEEDS = range(8)


def _null_p_values(noise_ratio: float) -> list[float]:
    out = []
    for seed in SEEDS:
        scene = make_scene(
            [], seed=300 + seed, n_poses=100, noise_px=NOISE_PX, shared_noise_px=SHARED_PX,
            climate="mission",
        )  # fmt: skip
        meas = scene.measurements
        train = split_train_test(meas.n, test_fraction=0.3, seed=seed, sol=meas.sol)
        out.append(lack_of_fit(scene.nominal, meas, train, noise_ratio=noise_ratio).p_value)
    return out


def test_shared_errors_cancel_in_the_epipolar_departure() -> None:
    scene = make_scene(
        [], seed=7, n_poses=150, noise_px=NOISE_PX, shared_noise_px=SHARED_PX, climate="mission"
    )
    noise = epipolar_noise(scene.nominal, scene.measurements)
    # the departures see the independent error only, not the total of about 0.071 px
    assert float(np.nanmedian(noise.sigma_px)) == pytest.approx(NOISE_PX, rel=0.2)


def test_nulls_with_shared_errors_are_flagged_without_the_noise_ratio() -> None:
    flagged = sum(p < 0.05 for p in _null_p_values(1.0))
    assert flagged >= len(SEEDS) // 2, flagged


def test_nulls_with_shared_errors_are_not_flagged_with_the_noise_ratio() -> None:
    p_values = _null_p_values(RATIO)
    assert sum(p < 0.05 for p in p_values) <= 1, p_values


def test_an_effect_outside_every_form_is_flagged_with_the_noise_ratio() -> None:
    effect = Effect("joint_offset", (("joint", 3),), (0.002,), period_sol=200.0, wave="sine")
    scene = make_scene(
        [effect], seed=4, n_poses=150, noise_px=NOISE_PX, shared_noise_px=SHARED_PX,
        climate="mission",
    )  # fmt: skip
    meas = scene.measurements
    train = split_train_test(meas.n, test_fraction=0.3, seed=0, sol=meas.sol)
    # the best constant offset: what a diagnosis that knew the cause but no wave would fit
    cause = Cause.make("joint_offset", joint=3)
    mean = np.mean([effect_value(effect, s, {})[0] for s in meas.sol[train]])
    u = lack_of_fit(scene.nominal, meas, train, changes=[(cause, [mean])], noise_ratio=RATIO)
    assert u.significant and u.p_value < 1e-3, u


def test_noise_ratio_below_one_is_refused() -> None:
    scene = make_scene([], seed=1, n_poses=40, noise_px=NOISE_PX)
    meas = scene.measurements
    with pytest.raises(ValueError, match=r"noise_ratio must be >= 1, got 0\.5"):
        lack_of_fit(scene.nominal, meas, np.arange(meas.n) % 3 > 0, noise_ratio=0.5)
