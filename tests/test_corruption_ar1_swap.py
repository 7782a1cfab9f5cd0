"""AR(1) jitter and left-right swaps: their statistics, chunking, exact resume and text form.

Statistical checks run on fixed seeds with tolerances of ``Z`` standard errors computed from
the sample size (never hand-tuned): the standard error of each estimate is written beside it.
"""

from __future__ import annotations

import math
import pickle
from typing import cast

import numpy as np
import pytest

from posekit.corruption import Composite, Observed, compose, parse
from posekit.corruption.ar1 import AR1Jitter
from posekit.corruption.dropout import Dropout
from posekit.corruption.jitter import Jitter
from posekit.corruption.swap import Swap, swap_pairs
from posekit.envs import ENVS, env_profile
from posekit.errors import PosekitError
from posekit.keypoints import KeypointSpec, keypoint_spec, known_envs
from tests.rngs import ScriptedRng

WALKER = keypoint_spec("Walker2d-v5")
HUMANOID = keypoint_spec("Humanoid-v5")
HOPPER = keypoint_spec("Hopper-v5")

#: standard errors allowed on a statistical estimate (two-sided, P(fail) ~ 6e-5 per check)
Z = 4.0


def errors_of(model, n, seed, spec=WALKER):
    """The errors a noise model adds to ``n`` steps of zero keypoints, ``(n, K, 2)``."""
    k = spec.num_keypoints
    episode = model.start(spec, np.random.default_rng(seed), np.zeros((k, 2)))
    return episode.corrupt(np.zeros((n, k, 2))).keypoints


def series(errors):
    """Every keypoint coordinate's error as a column: ``(n, K * 2)``, independent columns."""
    return errors.reshape(len(errors), -1)


def lag1(columns):
    """Pooled lag-1 autocorrelation of zero-mean columns (the mean is known to be 0)."""
    return float((columns[1:] * columns[:-1]).sum() / (columns**2).sum())


# --- AR(1) jitter -----------------------------------------------------------------------------


@pytest.mark.parametrize("sigma, rho", [(0.05, 0.8), (0.02, 0.5), (0.1, 0.95)])
def test_ar1_stationary_std_and_lag1_autocorrelation(sigma, rho):
    n = 20_000
    columns = series(errors_of(AR1Jitter(sigma, rho), n, seed=11))
    count = columns.size  # independent columns of one AR(1) each, pooled
    # the mean is known (0), so the variance estimate is the mean square; for an AR(1) the
    # squares are correlated with rho^(2|lag|): Var(s^2) = 2 sigma^4 (1 + rho^2) / ((1 - rho^2) N)
    # and, by the delta method, SE(s) = SE(s^2) / (2 sigma)
    std = math.sqrt(float((columns**2).mean()))
    se_std = sigma / math.sqrt(2 * count) * math.sqrt((1 + rho**2) / (1 - rho**2))
    assert abs(std - sigma) < Z * se_std
    # Bartlett: Var(r_1) = (1 - rho^2) / N for an AR(1)
    pairs = (n - 1) * columns.shape[1]
    assert abs(lag1(columns) - rho) < Z * math.sqrt((1 - rho**2) / pairs)
    # and lag 2 is rho^2; Bartlett for an AR(1): Var(r_2) = (1 - rho^2)(1 + 3 rho^2) / N
    r2 = float((columns[2:] * columns[:-2]).sum() / (columns**2).sum())
    se_r2 = math.sqrt((1 - rho**2) * (1 + 3 * rho**2) / ((n - 2) * columns.shape[1]))
    assert abs(r2 - rho**2) < Z * se_r2


def test_ar1_first_step_is_drawn_from_the_stationary_distribution():
    sigma, rho, episodes = 0.05, 0.9, 2_000
    first = np.concatenate(
        [series(errors_of(AR1Jitter(sigma, rho), 2, seed=[7, i]))[0] for i in range(episodes)]
    )
    # independent N(0, sigma^2) draws: SE(s) = sigma / sqrt(2 N); a start from the innovation
    # alone would give sqrt(1 - rho^2) sigma = 0.44 sigma, far outside
    assert abs(math.sqrt(float((first**2).mean())) - sigma) < Z * sigma / math.sqrt(2 * first.size)


def test_ar1_rho0_is_iid_gaussian_jitter():
    sigma, n = 0.05, 20_000
    ar1 = series(errors_of(AR1Jitter(sigma, 0.0), n, seed=3))
    plain = series(errors_of(Jitter(sigma), n, seed=4))  # other draws: a statistical comparison
    count = ar1.size
    for columns in (ar1, plain):
        assert abs(lag1(columns)) < Z / math.sqrt((n - 1) * columns.shape[1])
        # the distribution: quantiles of N(0, sigma^2) at 10%, 50%, 90%, each a binomial share
        for q, z in ((0.1, -1.2815515655446004), (0.5, 0.0), (0.9, 1.2815515655446004)):
            share = float((columns < z * sigma).mean())
            assert abs(share - q) < Z * math.sqrt(q * (1 - q) / count)
    # the two standard deviations agree within their joint standard error sigma / sqrt(N)
    std_ar1, std_plain = (math.sqrt(float((c**2).mean())) for c in (ar1, plain))
    assert abs(std_ar1 - std_plain) < Z * sigma / math.sqrt(count)


def test_ar1_rho0_draws_what_jitter_draws_from_the_same_generator():
    np.testing.assert_array_equal(
        errors_of(AR1Jitter(0.05, 0.0), 500, seed=8), errors_of(Jitter(0.05), 500, seed=8)
    )


def test_ar1_recursion_by_hand():
    """The errors follow e_0 = sigma z_0, e_t = rho e_(t-1) + sqrt(1 - rho^2) sigma z_t."""
    sigma, rho = 0.3, 0.6
    got = errors_of(AR1Jitter(sigma, rho), 50, seed=2)
    z = np.random.default_rng(2).normal(0.0, 1.0, size=got.shape)
    expected = np.empty_like(got)
    expected[0] = sigma * z[0]
    for t in range(1, 50):
        expected[t] = rho * expected[t - 1] + math.sqrt(1 - rho**2) * sigma * z[t]
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-15)


def test_ar1_sigma0_is_clean():
    k = WALKER.num_keypoints
    steps = np.random.default_rng(0).normal(size=(30, k, 2))
    episode = AR1Jitter(0.0, 0.7).start(WALKER, np.random.default_rng(1), steps[0])
    np.testing.assert_array_equal(episode.corrupt(steps).keypoints, steps)


# --- left-right swaps -------------------------------------------------------------------------


def test_every_env_has_its_left_right_pairs():
    assert set(ENVS) == set(known_envs())
    for env in known_envs():
        spec = keypoint_spec(env)
        paired = [name for pair in env_profile(env).pairs for name in pair]
        assert len(paired) == len(set(paired)), env
        # every body named as a left (or right) one is in a pair, with its partner by name
        sided = [n for n in spec.names if "left" in n or "right" in n]
        assert sorted(sided) == sorted(n for n in paired if "left" in n or "right" in n), env
        for right, left in env_profile(env).pairs:
            assert right == left.replace("left_", "right_").removesuffix("_left"), env
            spec.index(right), spec.index(left)
    assert swap_pairs(WALKER) == ((1, 4), (2, 5), (3, 6))
    names = [(HUMANOID.names[r], HUMANOID.names[left]) for r, left in swap_pairs(HUMANOID)]
    assert names == [
        ("right_thigh", "left_thigh"),
        ("right_shin", "left_shin"),
        ("right_foot", "left_foot"),
        ("right_upper_arm", "left_upper_arm"),
        ("right_lower_arm", "left_lower_arm"),
    ]


def test_hopper_has_no_pairs_and_swap_is_refused_there():
    assert env_profile("Hopper-v5").pairs == ()
    message = r"swap needs left/right keypoint pairs, and Hopper-v5 has none"
    with pytest.raises(PosekitError, match=message):
        swap_pairs(HOPPER)
    with pytest.raises(PosekitError, match=message):
        Swap(0.05, 5.0).check(HOPPER)
    with pytest.raises(PosekitError, match=message):
        parse("jitter sigma=0.05 + swap p=0.05 length=5").check(HOPPER)
    with pytest.raises(PosekitError, match=message):
        Swap(0.05, 5.0).start(HOPPER, np.random.default_rng(0), np.zeros((4, 2)))
    with pytest.raises(PosekitError, match="no profile for env .Toy-v0."):
        Swap(0.05, 5.0).check(KeypointSpec("Toy-v0", ("root", "hand")))
    Swap(0.05, 5.0).check(WALKER)
    Swap(0.05, 5.0).check(HUMANOID)


def test_swap_by_hand():
    """Swapped keypoints are exactly their partners during a burst, untouched outside it."""
    model = Swap(0.5, 2.0)  # rate 2/3, P(swapped -> swapped) 0.75, P(start) 0.5
    assert (model.rate, model.stay) == (pytest.approx(2 / 3), 0.75)
    # step 0: 0.9 >= 2/3 unswapped; 1: 0.4 < 0.5 starts; 2: 0.7 < 0.75 goes on; 3: 0.8 ends;
    # 4: 0.6 >= 0.5 none; then 0.99: none
    draws = ScriptedRng([0.9, 0.4, 0.7, 0.8, 0.6])
    k, n = WALKER.num_keypoints, 8
    keypoints = np.random.default_rng(0).normal(size=(n, k, 2))
    confidence = np.random.default_rng(1).uniform(size=(n, k))
    episode = model.start(WALKER, cast(np.random.Generator, draws), keypoints[0])
    seen = [episode(Observed(keypoints[t : t + 1], confidence[t : t + 1])) for t in range(n)]
    kp = np.concatenate([s.keypoints for s in seen])
    conf = np.concatenate([cast(np.ndarray, s.confidence) for s in seen])
    swapped = [1, 2]
    untouched = [0, 3, 4, 5, 6, 7]
    np.testing.assert_array_equal(kp[untouched], keypoints[untouched])
    np.testing.assert_array_equal(conf[untouched], confidence[untouched])
    i = WALKER.index
    for right, left in env_profile("Walker2d-v5").pairs:
        np.testing.assert_array_equal(kp[swapped, i(right)], keypoints[swapped, i(left)])
        np.testing.assert_array_equal(kp[swapped, i(left)], keypoints[swapped, i(right)])
        np.testing.assert_array_equal(conf[swapped, i(right)], confidence[swapped, i(left)])
    np.testing.assert_array_equal(kp[swapped, i("torso")], keypoints[swapped, i("torso")])


def swapped_flags(model, n, seed, spec=WALKER):
    """Whether each of ``n`` steps was swapped (keypoint x coordinates are their indices)."""
    k = spec.num_keypoints
    keypoints = np.zeros((n, k, 2))
    keypoints[..., 0] = np.arange(k)
    episode = model.start(spec, np.random.default_rng(seed), keypoints[0])
    right, left = swap_pairs(spec)[0]
    return episode.corrupt(keypoints).keypoints[:, right, 0] == left


def runs(flags, value):
    """Lengths of the runs of ``value`` that are complete (not cut by either end)."""
    edges = np.flatnonzero(np.diff(flags.astype(int))) + 1
    pieces = np.split(flags, edges)[1:-1]
    return np.array([len(piece) for piece in pieces if piece[0] == value])


@pytest.mark.parametrize("p, length", [(0.05, 5.0), (0.2, 2.5), (0.01, 20.0)])
def test_swap_rate_matches_p_and_length(p, length):
    model = Swap(p, length)
    rate = p * length / (p * length + 1 - p)
    assert model.rate == pytest.approx(rate)
    # binomial: one step of each of many independent episodes, the first and a later one (the
    # chain starts stationary, so every step is swapped with probability rate)
    episodes = 4_000
    marginal = np.array([swapped_flags(model, 31, seed=[5, i])[[0, 30]] for i in range(episodes)])
    for share in marginal.mean(axis=0):
        assert abs(share - rate) < Z * math.sqrt(rate * (1 - rate) / episodes)
    # one long run: the steps are Markov-correlated with eigenvalue lam, which inflates the
    # binomial variance by (1 + lam) / (1 - lam)
    n = 200_000
    flags = swapped_flags(model, n, seed=6)
    lam = model.stay - p
    assert abs(flags.mean() - rate) < Z * math.sqrt(rate * (1 - rate) / n * (1 + lam) / (1 - lam))
    # run lengths are geometric: unswapped with mean 1 / p, swapped (back-to-back bursts merged)
    # with mean length / (1 - p); SE = sqrt((1 - q) / q^2 / count) for exit probability q
    for value, q in ((False, p), (True, (1 - p) / length)):
        lengths = runs(flags, value)
        assert abs(lengths.mean() - 1 / q) < Z * math.sqrt((1 - q) / q**2 / len(lengths))


def test_swap_p1_swaps_every_pair_at_every_step_and_p0_never():
    k = HUMANOID.num_keypoints
    keypoints = np.random.default_rng(0).normal(size=(100, k, 2))
    order = np.arange(k)
    for right, left in swap_pairs(HUMANOID):
        order[right], order[left] = left, right
    for length in (1.0, 7.0):
        always = Swap(1.0, length).start(HUMANOID, np.random.default_rng(1), keypoints[0])
        np.testing.assert_array_equal(always.corrupt(keypoints).keypoints, keypoints[:, order])
        never = Swap(0.0, length).start(HUMANOID, np.random.default_rng(1), keypoints[0])
        np.testing.assert_array_equal(never.corrupt(keypoints).keypoints, keypoints)


# --- both: chunking, resume, composition, text --------------------------------------------------

CONDITIONS = [
    "ar1 sigma=0.05 rho=0.8",
    "ar1 sigma=0.05 rho=0.0",
    "swap p=0.05 length=5",
    "swap p=0.3 length=2",
    "swap p=0.05 length=5 + ar1 sigma=0.03 rho=0.7",
    "ar1 sigma=0.03 rho=0.7 + dropout-hold p=0.3 + swap p=0.1 length=3",
    "confidence sigma=0.1 + swap p=0.2 length=4 + burst-masked p=0.3 length=4.0",
    "jitter sigma=0.02 + ar1 sigma=0.05 rho=0.9 + bias-feet b=0.1 + swap p=0.2 length=2",
]


def observe(condition, spec, seed, initial, steps, chunks):
    episode = parse(condition).start(spec, np.random.default_rng(seed), initial)
    seen, t = [], 0
    for n in chunks:
        seen.append(episode.corrupt(steps[t : t + n]))
        t += n
    assert t == len(steps)
    kp = np.concatenate([s.keypoints for s in seen])
    if seen[0].confidence is None:
        return kp, None
    return kp, np.concatenate([cast(np.ndarray, s.confidence) for s in seen])


@pytest.mark.parametrize("spec", [WALKER, HUMANOID], ids=lambda s: s.env_id)
@pytest.mark.parametrize("condition", CONDITIONS)
def test_stepwise_equals_whole_episode(condition, spec):
    """The wrapper corrupts one step at a time, alignment a whole episode: the same numbers."""
    rng = np.random.default_rng(0)
    initial = rng.normal(size=(spec.num_keypoints, 2))
    steps = rng.normal(size=(600, *initial.shape))
    whole = observe(condition, spec, 9, initial, steps, [600])
    stepwise = observe(condition, spec, 9, initial, steps, [1] * 600)
    uneven = observe(condition, spec, 9, initial, steps, [1, 15, 3, 40, 300, 241])
    for other in (stepwise, uneven):
        np.testing.assert_array_equal(other[0], whole[0])
        assert (other[1] is None) == (whole[1] is None)
        if whole[1] is not None:
            np.testing.assert_array_equal(other[1], whole[1])
    assert not np.array_equal(whole[0], steps)
    other_seed = observe(condition, spec, 10, initial, steps, [600])
    assert not np.array_equal(other_seed[0], whole[0])


def test_corruption_never_changes_its_input():
    rng = np.random.default_rng(0)
    initial, steps = rng.normal(size=(7, 2)), rng.normal(size=(40, 7, 2))
    kept = steps.copy()
    for condition in CONDITIONS:
        observe(condition, WALKER, 1, initial, steps, [40])
        observe(condition, WALKER, 1, initial, steps, [1] * 40)
    np.testing.assert_array_equal(steps, kept)


@pytest.mark.parametrize("k", [0, 1, 37, 300])
@pytest.mark.parametrize("condition", CONDITIONS)
def test_an_episode_continues_exactly_from_its_state(condition, k):
    """Run k steps, get_state; a fresh episode set to that state continues identically."""
    m = 400
    spec = WALKER
    clean = np.random.default_rng(0).normal(size=(k + m, spec.num_keypoints, 2))
    corruption = parse(condition)
    episode = corruption.start(spec, np.random.default_rng([3, 4]), clean[0])
    for t in range(k):
        episode.corrupt(clean[t])
    state = pickle.loads(pickle.dumps(episode.get_state()))
    expected = [episode.corrupt(clean[t]) for t in range(k, k + m)]
    # started with another generator and other keypoints, then set to the state; fed in chunks
    other = corruption.start(spec, np.random.default_rng(99), clean[0] + 1.0)
    other.set_state(state)
    got = [other.corrupt(clean[k : k + 5]), other.corrupt(clean[k + 5 : k + m])]
    np.testing.assert_array_equal(
        np.concatenate([e.keypoints for e in expected]),
        np.concatenate([g.keypoints for g in got]),
    )
    if expected[0].confidence is None:
        assert all(g.confidence is None for g in got)
    else:
        np.testing.assert_array_equal(
            np.concatenate([cast(np.ndarray, e.confidence) for e in expected]),
            np.concatenate([cast(np.ndarray, g.confidence) for g in got]),
        )


def test_composition_order_and_child_generators():
    """``swap + ar1``: the swap first, then the noise, each part from its own child generator."""
    swap, ar1 = Swap(0.3, 4.0), AR1Jitter(0.05, 0.7)
    corruption = compose(swap, ar1)
    assert isinstance(corruption, Composite) and corruption.parts == (swap, ar1)
    k, n = WALKER.num_keypoints, 200
    steps = np.random.default_rng(0).normal(size=(n, k, 2))
    got = corruption.start(WALKER, np.random.default_rng(5), steps[0]).corrupt(steps).keypoints
    first, second = np.random.default_rng(5).spawn(2)
    swapped = swap.start(WALKER, first, steps[0]).corrupt(steps).keypoints
    noise = ar1.start(WALKER, second, steps[0]).corrupt(np.zeros_like(steps)).keypoints
    np.testing.assert_array_equal(got, swapped + noise)
    assert not np.array_equal(swapped, steps)


@pytest.mark.parametrize(
    "corruption",
    [
        AR1Jitter(0.05, 0.8),
        AR1Jitter(0.0, 0.0),
        AR1Jitter(1e-3, 0.999),
        Swap(0.05, 5.0),
        Swap(0.0, 1.0),
        Swap(1.0, 3.5),
        compose(Swap(0.05, 5.0), AR1Jitter(0.03, 0.7)),
        compose(AR1Jitter(0.03, 0.7), Dropout(0.3, "masked"), Swap(0.1, 2.0), Jitter(0.01)),
    ],
    ids=str,
)
def test_round_trip(corruption):
    text = corruption.text()
    assert parse(text) == corruption
    assert parse(text).text() == text


@pytest.mark.parametrize(
    "text, expected",
    [
        ("ar1 sigma=0.05 rho=0.8", AR1Jitter(0.05, 0.8)),
        ("ar1 rho=0 sigma=0.05", AR1Jitter(0.05, 0.0)),
        ("swap p=0.05 length=5", Swap(0.05, 5.0)),
        (
            "swap p=0.05 length=5 + ar1 sigma=0.03 rho=0.7",
            Composite((Swap(0.05, 5.0), AR1Jitter(0.03, 0.7))),
        ),
    ],
)
def test_parse_known_texts(text, expected):
    assert parse(text) == expected


def test_text_forms():
    assert AR1Jitter(0.05, 0.8).text() == "ar1 sigma=0.05 rho=0.8"
    assert Swap(0.05, 5).text() == "swap p=0.05 length=5.0"
    assert compose(Swap(0.05, 5), AR1Jitter(0.03, 0.7)).text() == (
        "swap p=0.05 length=5.0 + ar1 sigma=0.03 rho=0.7"
    )


@pytest.mark.parametrize(
    "text, pattern",
    [
        ("ar1 sigma=-0.1 rho=0.5", r"ar1 sigma must be >= 0, got -0.1"),
        ("ar1 sigma=0.1 rho=1", r"ar1 rho must be in \[0, 1\), got 1.0"),
        ("ar1 sigma=0.1 rho=-0.2", r"ar1 rho must be in \[0, 1\), got -0.2"),
        ("ar1 sigma=0.1", r"ar1 in 'ar1 sigma=0.1' needs rho=NUMBER"),
        ("ar1 sigma=0.1 rho=0.5 p=0.1", r"bad parameter 'p=0.1' for ar1 .* sigma=NUMBER rho="),
        ("jitter-ar1 sigma=0.1 rho=0.5", r"unknown corruption 'jitter-ar1'.*known: clean, ar1,"),
        ("swap p=1.5 length=5", r"swap p must be in \[0, 1\], got 1.5"),
        ("swap p=0.1 length=0.5", r"swap length must be a finite number >= 1, got 0.5"),
        ("swap p=0.1", r"swap in 'swap p=0.1' needs length=NUMBER"),
        ("swap-legs p=0.1 length=2", r"unknown corruption 'swap-legs'.*, swap$"),
    ],
)
def test_bad_condition_text(text, pattern):
    with pytest.raises(PosekitError, match=pattern):
        parse(text)


@pytest.mark.parametrize(
    "make, pattern",
    [
        (lambda: AR1Jitter(math.nan, 0.5), "ar1 sigma must be finite"),
        (lambda: AR1Jitter(0.1, True), "ar1 rho must be a number"),
        (lambda: Swap(0.1, math.inf), "swap length must be a finite number >= 1"),
        (lambda: Swap(0.1, "5"), "swap length must be a number"),  # type: ignore[arg-type]
        (lambda: Swap(-0.1, 2.0), r"swap p must be in \[0, 1\]"),
    ],
)
def test_bad_parameters(make, pattern):
    with pytest.raises(PosekitError, match=pattern):
        make()
