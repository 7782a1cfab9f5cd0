"""docs/results/paper/claims.py: the verdict rules on hand-built tables."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from tests.scripts import load_script


@pytest.fixture(scope="module")
def claims():
    return load_script("docs/results/paper/claims.py")


def _cells(rows: list[tuple]) -> pd.DataFrame:
    """(env, group, condition, seed, keypoint_mse, env_return, spearman, length) rows, all ok;
    the horizon keypoint MSE equal to the keypoint MSE (no falls) unless a test sets it."""
    columns = ["env", "group", "condition", "seed", "keypoint_mse", "env_return", "spearman"]
    frame = pd.DataFrame(rows, columns=[*columns, "length"])
    frame["keypoint_mse_horizon"] = frame["keypoint_mse"]
    frame["status"] = "ok"
    return frame


def _walker(zero: list[float], clean: list[float]) -> pd.DataFrame:
    rows = [
        ("Walker2d-v5", "main", "dropout-zero p=0.3", s, v, 0.0, 0.5, 100)
        for s, v in enumerate(zero)
    ]
    rows += [("Walker2d-v5", "main", "clean", s, v, 0.0, 1.0, 100) for s, v in enumerate(clean)]
    return _cells(rows)


def _main(claims, cells: pd.DataFrame, metric: str = "keypoint MSE") -> dict:
    """Claim 3's row of the main group on ``metric``."""
    (row,) = [
        r
        for r in claims.claim3(cells)
        if r["env"] == "Walker2d-v5 (main)" and r["measure"].startswith(metric)
    ]
    return row


SIX = ([0.5, 0.4, 0.9, 0.6, 0.5, 0.7], [0.1, 0.3, 0.2, 0.1, 0.2, 0.3])


def test_a_difference_settles_when_its_interval_excludes_0_and_p_is_below_005(claims):
    # at 3 pairs the interval is [min, max] of the per-seed differences and no p is below
    # 0.25: all three agreeing in sign no longer settles
    row = _main(claims, _walker([0.5, 0.4, 0.9], [0.1, 0.3, 0.2]))
    assert (row["ci_low"], row["ci_high"]) == pytest.approx((0.1, 0.7))
    assert row["verdict"] == "not settled" and "p not below 0.05" in row["detail"]
    # at 6 pairs all in one sign: p = 2/64
    row = _main(claims, _walker(*SIX))
    assert row["verdict"] == "supported" and "permutation p = 0.0312" in row["detail"]
    zero, clean = SIX
    row = _main(claims, _walker(clean, zero))
    assert row["verdict"] == "contradicted"
    mixed = _walker([0.5, 0.2, 0.9, 0.6, 0.1, 0.7], clean)
    assert _main(claims, mixed)["verdict"] == "not settled"


def test_fewer_than_three_seeds_never_settle(claims):
    row = _main(claims, _walker([0.5, 0.4], [0.1, 0.3]))
    assert row["ci_low"] > 0  # the interval alone would settle it
    assert row["verdict"] == "not settled" and "under 3 seeds" in row["detail"]


def test_a_group_without_cells_is_a_row_that_says_so(claims):
    rows = claims.claim3(_walker(*SIX))
    followup = next(r for r in rows if "followup" in r["env"])
    assert followup["verdict"] == "no data" and "dropout-zero p=0.3" in followup["detail"]
    table = pd.DataFrame(rows, columns=claims.COLUMNS)
    assert claims.overall(table, 3, 3) == "waits for data"
    main = table[table.env == "Walker2d-v5 (main)"]
    assert claims.overall(main, 3, 1) == "supported"
    # a contradiction decides whatever else is missing
    zero, clean = SIX
    contradicted = claims.claim3(_walker(clean, zero))
    assert claims.overall(pd.DataFrame(contradicted, columns=claims.COLUMNS), 3, 3) == (
        "contradicted"
    )


def test_the_horizon_metric_decides_and_a_disagreement_is_named(claims):
    cells = _walker(*SIX)
    # the zero cells fell early: their own-steps MSE is low, their horizon MSE high
    falls = cells.condition == "dropout-zero p=0.3"
    cells.loc[falls, "keypoint_mse"] = 0.01
    assert _main(claims, cells)["verdict"] == "contradicted"
    assert _main(claims, cells, "horizon keypoint MSE")["verdict"] == "supported"
    table = pd.DataFrame(claims.claim3(cells), columns=claims.COLUMNS)
    main = table[table.env == "Walker2d-v5 (main)"]
    assert (
        claims.overall(main, 3, 1) == "supported (metrics disagree: on keypoint MSE contradicted)"
    )


def _experts(claims, shift: dict[int, float], seeds: int = 5) -> list[dict]:
    """Claim 3 over three Walker2d experts whose zero − clean differences are ``shift[e]``
    plus a small per-seed spread."""
    rows = []
    for expert, group in claims.EXPERTS:
        for s in range(seeds):
            rows.append(("Walker2d-v5", group, "clean", s, 0.1, 0.0, 1.0, 1000))
            value = 0.1 + shift[expert] + 0.001 * s
            rows.append(("Walker2d-v5", group, "dropout-zero p=0.3", s, value, 0.0, 0.5, 1000))
    return claims.claim3(_cells(rows))


def test_the_pooled_row_resamples_experts_and_flips_signs_within_them(claims):
    rows = _experts(claims, {0: 0.05, 1: 0.04, 2: 0.06})
    pooled = next(r for r in rows if "pooled" in r["env"] and r["measure"].startswith("key"))
    # the mean of the experts' means; 15 pairs all positive: exact p = 2 / 2^15
    assert pooled["value"] == pytest.approx((0.05 + 0.04 + 0.06) / 3 + 0.002)
    assert pooled["verdict"] == "supported" and "p = 6.1e-05" in pooled["detail"]
    assert pooled["ci_low"] > 0 and pooled["n"] == 15
    # the other experts' own rows (5 pairs) cannot settle: 2/32 is not below 0.05
    own = [r for r in rows if "(expert 1" in r["env"] and r["measure"].startswith("key")]
    assert [r["verdict"] for r in own] == ["not settled"]
    # experts that disagree: the interval over experts spans 0, and the detail says so
    split = _experts(claims, {0: 0.05, 1: -0.08, 2: 0.05})
    pooled = next(r for r in split if "pooled" in r["env"] and r["measure"].startswith("key"))
    assert pooled["ci_low"] < 0 < pooled["ci_high"] and pooled["verdict"] == "not settled"
    share = float(pooled["detail"].split("share of variance ")[1].split("%")[0])
    assert share > 90  # nearly all of the spread is between experts


def test_the_stratified_sign_flip_test_on_a_hand_case(claims):
    import numpy as np

    # two experts of two pairs each, all positive: 2 of the 16 flips are as extreme
    assert claims._stratified_sign_flip([np.array([1.0, 1.0]), np.array([2.0, 2.0])]) == 2 / 16
    # equal and opposite experts: every flip is as extreme as the observed 0
    assert claims._stratified_sign_flip([np.array([1.0, 1.0]), np.array([-1.0, -1.0])]) == 1.0
    # one-way ANOVA share: groups (0, 2) and (10, 12): MSW 2, MSB 100, n0 2 -> 49 / 51
    share = claims._between_share([np.array([0.0, 2.0]), np.array([10.0, 12.0])])
    assert share == pytest.approx(49 / 51)


def _hopper(length: int) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Two low-alignment corrupted conditions with a stable seed; clean seeds 1000 and 300."""
    rows = [("Hopper-v5", "main", "clean", 0, 0.1, 0.0, 1.0, length)]
    rows += [("Hopper-v5", "main", "clean", 1, 0.1, 0.0, 1.0, 300)]
    for condition in ("dropout-zero p=0.3", "jitter sigma=0.1"):
        rows += [("Hopper-v5", "main", condition, s, 0.1, 0.0, 0.2, length) for s in (0, 1, 2)]
    cells = _cells(rows)
    episodes = cells[["env", "group", "condition", "seed", "length"]]
    return cells, episodes


def test_claim5_is_not_testable_with_a_reference_shorter_than_the_limit(claims):
    cells, episodes = _hopper(1000)
    (row,) = claims.claim5(cells, episodes, 1000.0)
    assert row["verdict"] == "supported"  # 2 conditions count, clean ratio 1000 / 300
    (row,) = claims.claim5(cells, episodes, 322.0)
    assert row["verdict"] == "not testable" and "would say supported" in row["detail"]
    (row,) = claims.claim5(cells, episodes)  # no Table 1: not known to be long enough
    assert row["verdict"] == "not testable" and "not in Table 1" in row["detail"]
    # a clean training that is not variable contradicts the claim whatever (a) would say
    steady = cells.assign(length=cells.length.where(cells.condition != "clean", 320))
    (row,) = claims.claim5(steady, episodes, 322.0)
    assert row["verdict"] == "contradicted"
    # part (a) failing contradicts even with a single clean seed
    short, short_episodes = _hopper(999)
    single = short[~((short.condition == "clean") & (short.seed == 1))]
    (row,) = claims.claim5(single, short_episodes, 1000.0)
    assert row["verdict"] == "contradicted"


def test_claim6a_is_not_testable_without_a_known_long_reference(claims):
    rows = [("Humanoid-v5", "main", c, s, 0.1, 0.0, 0.9, 60) for c in ("clean",) for s in (0, 1, 2)]
    cells = _cells(rows)
    assert claims.claim6(cells, 1000.0)[0]["verdict"] == "supported"
    assert claims.claim6(cells, 150.0)[0]["verdict"] == "not testable"
    assert claims.claim6(cells)[0]["verdict"] == "not testable"
    assert claims.claim6(cells)[1]["verdict"] == "no data"  # no masked cells for part (b)


def test_claim1_needs_an_alignment_to_collapse(claims):
    def sweep(low: float | list[float], high: float) -> pd.DataFrame:
        lows = low if isinstance(low, list) else [low + 0.01 * s for s in range(10)]
        rows = [("Walker2d-v5", "zero", 0.1, s, v) for s, v in enumerate(lows)]
        rows += [("Walker2d-v5", "zero", 0.7, s, high + 0.01 * s) for s in range(10)]
        return pd.DataFrame(rows, columns=["env", "rule", "p", "seed", "spearman"])

    def walker(table: pd.DataFrame) -> dict:
        return next(r for r in claims.claim1(table) if r["env"] == "Walker2d-v5")

    supported = walker(sweep(0.8, 0.1))
    assert supported["verdict"] == "supported" and "keeps 17%" in supported["detail"]
    fall = walker(sweep(0.8, 0.6))
    assert fall["verdict"] == "contradicted"  # settled below 0, but keeps 75%: no collapse
    # nothing to collapse: a mean of exactly 0 (no division by zero) or below
    for lows in ([-0.5, 0.5, 0.0, -0.25, 0.25] * 2, -0.1):
        row = walker(sweep(lows, -0.9))
        assert row["verdict"] == "not settled" and "not above 0" in row["detail"]
    nan = sweep(0.8, 0.1)
    nan.loc[0, "spearman"] = math.nan  # a constant reward's Spearman: left out, not NaN-summed
    row = walker(nan)
    assert row["verdict"] == "supported" and "nan" not in row["detail"]
    assert row["n"] == 9 and [r["verdict"] for r in claims.claim1(nan)][1:] == ["no data"] * 2


def test_the_control_rows_stand_beside_claim_4_without_deciding_it(claims):
    rows = []
    for s in range(6):
        for condition, ret, mse in (
            ("dropout-zero p=0.3", 100.0 + s, 0.30),
            ("dropout-masked p=0.3", 300.0 + s, 0.10 + 0.01 * s),
            ("dropout-rescaled p=0.3", 200.0 + 2 * s, 0.20),
        ):
            rows.append(("Walker2d-v5", "followup", condition, s, mse, ret, 0.5, 1000))
    table = pd.DataFrame(claims.claim4(_cells(rows)), columns=claims.COLUMNS)
    control = table[table.env == "Walker2d-v5 (followup, control)"]
    assert list(control.measure) == ["env return rescaled − zero", "env return masked − rescaled"]
    assert list(control.verdict) == [
        "control: supported",
        "control: env return higher, horizon MSE lower",
    ]
    followup = table[table.env == "Walker2d-v5 (followup)"]
    assert set(followup.verdict) == {"supported"}
    # the controls and the missing 200k groups never count as a contradiction
    assert "contradicted" not in claims.overall(table, 4, 3)
