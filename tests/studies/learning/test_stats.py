"""Shares and gains with bootstrap intervals, plain and regression-adjusted, on known answers."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.studies.learning.stats import adjusted_rows, benefit_rows, gain_ci, saved_ci, share_ci


def test_share_intervals_resample_tasks() -> None:
    rng = np.random.default_rng(0)
    oracle = rng.normal(100, 10, 400)
    default = oracle + 10 + rng.normal(0, 1, 400)
    half = oracle + 5 + rng.normal(0, 1, 400)
    got = share_ci(default, half, oracle, repeats=2, seed=0)
    share, ci = got["share"], got["ci95"]
    assert share is not None and share == pytest.approx(0.5, abs=0.02)
    assert ci is not None and ci[0] < share < ci[1]
    assert ci[1] - ci[0] < 0.05  # common random numbers: a narrow interval
    assert share_ci(oracle, half, oracle, repeats=1, seed=0) == {"share": None, "ci95": None}
    gain = gain_ci(default, oracle, repeats=2, seed=0)
    assert gain["resolved"] and gain["seconds"] == pytest.approx(10.0, abs=0.2)
    assert gain["ci95"][0] < gain["seconds"] < gain["ci95"][1]


def test_a_gain_within_noise_is_not_resolved() -> None:
    """A dataset whose oracle saves nothing (the depot's 0.01 s): every share is a ratio of
    noise, and the gain says so."""
    rng = np.random.default_rng(3)
    default = rng.normal(120, 15, 2000)
    oracle = default + rng.normal(0, 5, 2000)  # same routes up to noise: no gain at all
    gain = gain_ci(default, oracle, repeats=2, seed=0)
    assert not gain["resolved"] and gain["ci95"][0] < 0 < gain["ci95"][1]
    # no run noise (the true model): a sure gain of 6 ms per 62 s trip is still none to share
    trip = rng.uniform(40, 80, 4000)
    gain = gain_ci(trip + 0.006, trip, repeats=1, seed=0)
    assert gain["ci95"][0] > 0 and gain["of_trip"] < 1e-3 and not gain["resolved"]


def _synthetic(
    rng: np.random.Generator, m: dict[str, np.ndarray], repeats: int
) -> tuple[dict[str, np.ndarray], dict[str, tuple[np.ndarray, np.ndarray]]]:
    """Runs y = task mean + 2 x (c - E[c]) + noise, c - E[c] of each planner's own route."""
    n = m["default"].size
    times, controls = {}, {}
    for k, mean in m.items():
        dev = rng.normal(0, 8, n * repeats)
        expected = np.repeat(mean, repeats)
        times[k] = expected + 2.0 * dev + rng.normal(0, 3, n * repeats)
        controls[k] = (expected + dev, expected)
    return times, controls


def test_the_adjusted_share_is_unbiased_and_narrower_on_a_known_answer() -> None:
    rng = np.random.default_rng(1)
    n, repeats = 300, 2
    base = rng.uniform(100, 200, n)
    m = {"default": base + 10.0, "learned": base + 4.0, "oracle": base}  # share 0.6 exactly
    plain, adjusted, widths, betas = [], [], [], []
    for rep in range(60):
        times, controls = _synthetic(rng, m, repeats)
        rows, adj, gain = adjusted_rows(times, controls, repeats, seed=rep)
        assert gain["resolved"] and gain["ci95"][0] < gain["seconds"] < gain["ci95"][1]
        learned = next(r for r in rows if r["planner"] == "learned")["share"]
        raw = share_ci(times["default"], times["learned"], times["oracle"], repeats, seed=rep)
        assert learned["share"] is not None and raw["share"] is not None
        assert learned["ci95"] is not None and raw["ci95"] is not None
        adjusted.append(learned["share"])
        plain.append(raw["share"])
        widths.append((learned["ci95"][1] - learned["ci95"][0], raw["ci95"][1] - raw["ci95"][0]))
        betas.append(adj["beta"])
    se = np.std(adjusted, ddof=1) / np.sqrt(len(adjusted))
    assert abs(np.mean(adjusted) - 0.6) < 3 * se  # unbiased within Monte Carlo error
    assert np.std(adjusted) < 0.5 * np.std(plain)  # the control's share of the noise is gone
    w = np.array(widths)
    assert np.all(w[:, 0] < w[:, 1])
    assert np.mean(betas) == pytest.approx(2.0, abs=0.1)  # the slope the runs were made with


def test_seconds_saved_have_an_interval_from_the_same_task_resamples() -> None:
    rng = np.random.default_rng(2)
    oracle = rng.normal(100, 10, 600)
    default = oracle + 10 + rng.normal(0, 1, 600)
    half = oracle + 5 + rng.normal(0, 1, 600)
    got = saved_ci(default, half, repeats=2, seed=0)
    lo, hi = got["ci95"]
    assert got["seconds"] == pytest.approx(float(default.mean() - half.mean()), abs=1e-3)
    assert lo < got["seconds"] < hi and lo < 5.0 < hi and hi - lo < 0.5
    assert saved_ci(default, default, repeats=2, seed=0) == {"seconds": 0.0, "ci95": [0.0, 0.0]}
    rows = benefit_rows({"default": default, "half": half, "oracle": oracle}, 2, 0)
    assert [r["planner"] for r in rows] == ["default", "oracle"]  # ORDER's planners only
    times = {"default": default, "learned": half, "oracle": oracle}
    for r in benefit_rows(times, 2, 0):
        assert r["saved"] == saved_ci(default, times[r["planner"]], 2, 0)
    controls = {k: (v, v) for k, v in times.items()}  # no deviation: adjusted = plain
    adjusted, _, _ = adjusted_rows(times, controls, 2, 0)
    for r in adjusted:
        assert r["saved"]["seconds"] == pytest.approx(
            saved_ci(default, times[r["planner"]], 2, 0)["seconds"], abs=2e-3
        )
