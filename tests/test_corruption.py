"""Corruption models: hand-computed cases, properties, bad parameters."""

from __future__ import annotations

import math

import numpy as np
import pytest

from posekit.corruption import Clean, Composite, Observed, compose, parse
from posekit.corruption.base import FAMILIES, DrawBuffer
from posekit.corruption.bias import Bias
from posekit.corruption.burst import BurstDropout
from posekit.corruption.confidence import ConfidenceWeighting
from posekit.corruption.dropout import Dropout
from posekit.corruption.jitter import Jitter
from posekit.errors import PosekitError
from posekit.keypoints import KeypointSpec, keypoint_spec, known_envs
from posekit.reward import MASK_EPS, pose_error, pose_reward
from posekit.wrappers import episode_rng
from tests.rngs import scripted

TOY = KeypointSpec("Toy-v0", ("root", "hand"), {"feet": ("hand",)})
WALKER = keypoint_spec("Walker2d-v5")


def run_steps(episode, steps):
    """Feed an episode one step at a time; return the observed (N, K, 2) and confidence."""
    seen = [episode.corrupt(p) for p in steps]
    kp = np.concatenate([s.keypoints for s in seen])
    conf = None if seen[0].confidence is None else np.concatenate([s.confidence for s in seen])
    return kp, conf


def errors(kp, conf, reference):
    return [
        float(pose_error(kp[t], reference, mask=None if conf is None else conf[t]))
        for t in range(len(kp))
    ]


# --- the 2-keypoint case where zero, hold and masked give different, known errors ------------

REF2 = np.array([[1.0, 0.0], [0.0, 1.0]])
RESET2 = np.array([[1.0, 1.0], [3.0, 1.0]])  # keypoints of the reset state
STEPS2 = np.array(
    [
        [[1.0, 0.5], [2.0, 1.0]],  # clean error 0.25 + 4 = 4.25
        [[2.0, 0.0], [0.0, 1.0]],  # clean error 1 + 0 = 1
        [[5.0, 5.0], [5.0, 5.0]],  # clean error 16+25 + 25+16 = 82
    ]
)
# draws < p = 0.5 mean missing: step 0 keypoint 1, step 1 keypoint 0, step 2 both
DRAWS2 = [0.9, 0.1, 0.1, 0.9, 0.1, 0.1]
EXPECTED2 = {
    # missing -> (0, 0): [0.25 + 1, 1 + 0, 1 + 1]
    "zero": [1.25, 1.0, 2.0],
    # missing -> last value seen: step 0 keypoint 1 holds the reset (3, 1): 0.25 + 9;
    # step 1 keypoint 0 holds step 0's (1, 0.5): 0.25 + 0; step 2 holds (1, 0.5), (0, 1)
    "hold": [9.25, 0.25, 0.25],
    # missing -> left out, mean over the visible: [0.25 / 1, 0 / 1, 0 / 0]
    "masked": [0.25 / (1 + MASK_EPS), 0.0, 0.0],
}


@pytest.mark.parametrize("rule", ["zero", "hold", "masked"])
def test_dropout_rules_by_hand(rule):
    episode = Dropout(0.5, rule).start(TOY, scripted(DRAWS2), RESET2)
    kp, conf = run_steps(episode, STEPS2)
    got = errors(kp, conf, REF2)
    assert got == pytest.approx(EXPECTED2[rule], rel=1e-15, abs=0)
    rewards = [float(pose_reward(e)) for e in got]
    assert rewards == pytest.approx([math.exp(-5 * e) for e in EXPECTED2[rule]], rel=1e-14)


def test_the_three_rules_differ_from_each_other_and_from_clean():
    clean = errors(STEPS2, None, REF2)
    assert clean == [4.25, 1.0, 82.0]
    firsts = {EXPECTED2[r][0] for r in EXPECTED2} | {clean[0]}
    assert len(firsts) == 4


def test_p1_every_keypoint_missing_by_hand():
    rng = np.random.default_rng(0)
    steps = rng.normal(size=(5, 2, 2))
    zero_e = float(pose_error(np.zeros((2, 2)), REF2))  # ||ref||^2 summed = 2
    hold_e = float(pose_error(RESET2, REF2))  # (0 + 1) + (9 + 0) = 10
    assert (zero_e, hold_e) == (2.0, 10.0)
    for rule, expected in (("zero", zero_e), ("hold", hold_e), ("masked", 0.0)):
        episode = Dropout(1.0, rule).start(TOY, np.random.default_rng(1), RESET2)
        kp, conf = run_steps(episode, steps)
        assert errors(kp, conf, REF2) == [expected] * 5
    episode = Dropout(1.0, "hold").start(TOY, np.random.default_rng(1), RESET2)
    np.testing.assert_array_equal(run_steps(episode, steps)[0], np.broadcast_to(RESET2, (5, 2, 2)))


# --- properties ----------------------------------------------------------------------------


def random_episode(k=7, n=30, seed=0):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(k, 2)), rng.normal(size=(n, k, 2))


@pytest.mark.parametrize("rule", ["zero", "hold"])
def test_p0_dropout_is_clean(rule):
    initial, steps = random_episode()
    episode = Dropout(0.0, rule).start(WALKER, np.random.default_rng(3), initial)
    kp, conf = run_steps(episode, steps)
    assert conf is None
    np.testing.assert_array_equal(kp, steps)
    ref = np.zeros((7, 2))
    assert errors(kp, conf, ref) == errors(steps, None, ref)


def test_p0_masked_is_the_weighted_mean():
    initial, steps = random_episode()
    kp, conf = run_steps(
        Dropout(0.0, "masked").start(WALKER, np.random.default_rng(3), initial), steps
    )
    np.testing.assert_array_equal(kp, steps)
    np.testing.assert_array_equal(conf, np.ones((30, 7)))


def test_sigma0_jitter_is_clean():
    initial, steps = random_episode()
    kp, conf = run_steps(Jitter(0.0).start(WALKER, np.random.default_rng(3), initial), steps)
    assert conf is None
    np.testing.assert_array_equal(kp, steps)


def test_jitter_noise_has_sigma():
    initial, _ = random_episode()
    steps = np.zeros((4000, 7, 2))
    observed = Jitter(0.05).start(WALKER, np.random.default_rng(3), initial).corrupt(steps)
    assert observed.keypoints.std() == pytest.approx(0.05, rel=0.03)
    assert abs(observed.keypoints.mean()) < 0.002


def test_hold_memory_belongs_to_its_episode():
    model = Dropout(0.5, "hold")
    first_reset, steps = random_episode(seed=1)
    second_reset, _ = random_episode(seed=2)
    # episode one sees every keypoint of its first step, so its memory becomes steps[0] ...
    first = model.start(WALKER, scripted([0.9] * 7), first_reset)
    np.testing.assert_array_equal(first.corrupt(steps[0]).keypoints[0], steps[0])
    # ... and episode two, everything missing, holds its own reset keypoints, not steps[0]
    second = model.start(WALKER, scripted([0.1] * 21), second_reset)
    kp, _ = run_steps(second, steps[1:4])
    np.testing.assert_array_equal(kp, np.broadcast_to(second_reset, (3, 7, 2)))


def test_hold_mid_episode_keeps_last_visible_value():
    initial, steps = random_episode(k=2, n=4)
    # keypoint 0: visible, missing, missing, visible; keypoint 1: missing throughout
    draws = [0.9, 0.1, 0.1, 0.1, 0.1, 0.1, 0.9, 0.1]
    kp, _ = run_steps(Dropout(0.5, "hold").start(TOY, scripted(draws), initial), steps)
    np.testing.assert_array_equal(kp[:, 0], [steps[0, 0], steps[0, 0], steps[0, 0], steps[3, 0]])
    np.testing.assert_array_equal(kp[:, 1], np.broadcast_to(initial[1], (4, 2)))


CONDITIONS = [
    "jitter sigma=0.05",
    "dropout-zero p=0.3",
    "dropout-hold p=0.3",
    "dropout-masked p=0.3",
    "burst-zero p=0.3 length=4.0",
    "burst-hold p=0.3 length=4.0",
    "burst-masked p=0.3 length=4.0",
    "confidence sigma=0.1",
    "jitter sigma=0.05 + dropout-hold p=0.3",
    "jitter sigma=0.02 + dropout-masked p=0.5 + bias-feet b=0.1",
    "confidence sigma=0.1 + burst-masked p=0.2 length=3.0",
]


def observe(condition, seed, initial, steps, chunks=None, spec=WALKER):
    episode = parse(condition).start(spec, np.random.default_rng(seed), initial)
    chunks = chunks or [1] * len(steps)
    kp, conf, t = [], [], 0
    for n in chunks:
        seen = episode.corrupt(steps[t : t + n])
        kp.append(seen.keypoints)
        conf.append(seen.confidence)
        t += n
    if any(c is None for c in conf):
        return np.concatenate(kp), None
    return np.concatenate(kp), np.concatenate([c for c in conf if c is not None])


@pytest.mark.parametrize("condition", CONDITIONS)
def test_fixed_seed_reproduces_and_other_seed_differs(condition):
    initial, steps = random_episode(n=40)
    a, ca = observe(condition, 5, initial, steps)
    b, cb = observe(condition, 5, initial, steps)
    c, cc = observe(condition, 6, initial, steps)
    np.testing.assert_array_equal(a, b)
    if ca is not None:
        np.testing.assert_array_equal(ca, cb)
    differs = not np.array_equal(a, c) or (ca is not None and not np.array_equal(ca, cc))
    assert differs


def _first_env(text: str) -> KeypointSpec:
    """The first registered env ``text`` applies to."""
    for spec in map(keypoint_spec, known_envs()):
        try:
            parse(text).check(spec)
        except PosekitError:
            continue
        return spec
    raise AssertionError(f"{text!r} applies to no registered env")


#: every registered family's examples that start unbound, masked dropout at a rate where
#: its draws matter (its example is p=1.0), and the compositions above
EVERY_FAMILY = [
    *(text for _, cls in sorted(FAMILIES.items()) if not cls.binds_to for text in cls.examples),
    "dropout-masked p=0.3",
    *(c for c in CONDITIONS if "+" in c),
]


@pytest.mark.parametrize("condition", EVERY_FAMILY)
def test_stepwise_equals_whole_episode(condition):
    """The wrapper corrupts one step at a time, alignment a whole episode: same numbers (on
    the first env the condition applies to)."""
    spec = _first_env(condition)
    initial, steps = random_episode(k=spec.num_keypoints, n=300)
    whole = observe(condition, 9, initial, steps, chunks=[300], spec=spec)
    stepwise = observe(condition, 9, initial, steps, spec=spec)
    uneven = observe(condition, 9, initial, steps, chunks=[1, 15, 3, 40, 200, 41], spec=spec)
    for other in (stepwise, uneven):
        np.testing.assert_array_equal(other[0], whole[0])
        if whole[1] is not None:
            np.testing.assert_array_equal(other[1], whole[1])


def test_corruption_never_changes_its_input():
    initial, steps = random_episode(n=10)
    kept = steps.copy()
    for condition in CONDITIONS:
        observe(condition, 1, initial, steps)
    np.testing.assert_array_equal(steps, kept)


def test_burst_missing_fraction_and_mean_length():
    p, length, k, n = 0.3, 5.0, 4, 20_000
    episode = BurstDropout(p, length, "masked").start(
        keypoint_spec("Hopper-v5"), np.random.default_rng(2024), np.zeros((k, 2))
    )
    confidence = episode.corrupt(np.zeros((n, k, 2))).confidence
    assert confidence is not None
    missing = confidence == 0.0
    assert missing.mean() == pytest.approx(p, abs=0.03)
    runs: list[int] = []
    for column in missing.T:
        edges = np.diff(np.concatenate([[0], column.astype(int), [0]]))
        runs.extend(np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1))
    assert np.mean(runs) == pytest.approx(length, abs=0.5)
    assert BurstDropout(p, length).onset == pytest.approx(p / (length * (1 - p)))
    assert BurstDropout(p, length).recovery == 1 / length


def test_bias_shifts_every_coordinate_of_the_group():
    initial, steps = random_episode()
    out = Bias(0.05, "feet").start(WALKER, np.random.default_rng(0), initial).corrupt(steps)
    assert out.confidence is None
    shift = np.zeros((7, 2))
    shift[[3, 6]] = 0.05  # foot, foot_left: both x and z
    np.testing.assert_allclose(out.keypoints, steps + shift, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(out.keypoints[:, [0, 1, 2, 4, 5]], steps[:, [0, 1, 2, 4, 5]])
    humanoid = keypoint_spec("Humanoid-v5")
    arms = (
        Bias(-0.1, "arms")
        .start(humanoid, np.random.default_rng(0), np.zeros((13, 2)))  # draws nothing
        .corrupt(np.zeros((2, 13, 2)))
    )
    expected = np.zeros((2, 13, 2))
    expected[:, 9:] = -0.1
    np.testing.assert_array_equal(arms.keypoints, expected)


def test_confidence_weighting():
    initial, steps = random_episode(n=5000)
    out = ConfidenceWeighting(0.2).start(WALKER, np.random.default_rng(0), initial).corrupt(steps)
    c = out.confidence
    assert c is not None
    assert c.shape == (5000, 7) and c.min() >= 0.0 and c.max() < 1.0
    assert c.mean() == pytest.approx(0.5, abs=0.01)
    # noise sd grows as confidence falls: sd = sigma * (1 - c), so E[noise^2] = sigma^2 / 3
    noise = out.keypoints - steps
    assert np.mean(noise**2) == pytest.approx(0.2**2 / 3, rel=0.05)
    sure = c > 0.95
    assert np.abs(noise[sure]).max() <= 6 * 0.2 * 0.05
    # sigma = 0: positions untouched, weights are the confidences
    out0 = ConfidenceWeighting(0.0).start(WALKER, np.random.default_rng(0), initial).corrupt(steps)
    np.testing.assert_array_equal(out0.keypoints, steps)


def test_composite_order_and_child_generators():
    c = compose(Jitter(0.05), Dropout(0.3, "masked"))
    assert isinstance(c, Composite) and [p.name for p in c.parts] == ["jitter", "dropout-masked"]
    assert compose(Clean(), Jitter(0.05), Clean()) == Jitter(0.05)
    assert compose(Clean()) == Clean() and compose() == Clean()
    assert compose(c, Bias(0.1)).parts == (Jitter(0.05), Dropout(0.3, "masked"), Bias(0.1))
    # each part draws from its own child generator, in order
    initial, steps = random_episode(n=10)
    got = c.start(WALKER, np.random.default_rng(4), initial).corrupt(steps)
    jitter_rng, dropout_rng = np.random.default_rng(4).spawn(2)
    manual = Jitter(0.05).start(WALKER, jitter_rng, initial).corrupt(steps)
    manual = Dropout(0.3, "masked").start(WALKER, dropout_rng, initial)(manual)
    np.testing.assert_array_equal(got.keypoints, manual.keypoints)
    np.testing.assert_array_equal(got.confidence, manual.confidence)


def test_confidence_merges_multiplicatively():
    initial, steps = random_episode(n=50)
    c = parse("confidence sigma=0.1 + dropout-masked p=0.5")
    out = c.start(WALKER, np.random.default_rng(0), initial).corrupt(steps)
    conf_rng, drop_rng = np.random.default_rng(0).spawn(2)
    alone = ConfidenceWeighting(0.1).start(WALKER, conf_rng, initial).corrupt(steps).confidence
    visible = Dropout(0.5, "masked").start(WALKER, drop_rng, initial).corrupt(steps).confidence
    assert alone is not None and visible is not None
    np.testing.assert_array_equal(out.confidence, alone * visible)


def test_clean_is_identity():
    initial, steps = random_episode()
    out = Clean().start(WALKER, np.random.default_rng(0), initial).corrupt(steps)
    assert out.keypoints is not None and out.confidence is None
    np.testing.assert_array_equal(out.keypoints, steps)
    assert Clean().parts == ()


def test_single_step_input_shape():
    initial, steps = random_episode()
    out = Dropout(0.3).start(WALKER, np.random.default_rng(0), initial).corrupt(steps[0])
    assert isinstance(out, Observed) and out.keypoints.shape == (1, 7, 2)


def test_draw_buffer_hands_out_the_stream_in_order_and_read_only():
    rng = np.random.default_rng(11)
    buffer = DrawBuffer(lambda n: rng.random((n, 3)))
    parts = [buffer.take(n) for n in (1, 15, 3, 40, 0, 300, 2)]
    expected = np.random.default_rng(11).random((361, 3))
    np.testing.assert_array_equal(np.concatenate(parts), expected)
    with pytest.raises(ValueError):
        parts[0][0, 0] = 1.0


@pytest.mark.parametrize("seed, episode", [(0, 0), (3, 5), (2**32 - 1, 7), (2**32, 1), (2**40, 0)])
def test_episode_rng_is_default_rng_of_seed_and_episode(seed, episode):
    np.testing.assert_array_equal(
        episode_rng(seed, episode).random(8), np.random.default_rng([seed, episode]).random(8)
    )


# --- bad parameters ------------------------------------------------------------------------


@pytest.mark.parametrize(
    "make, pattern",
    [
        (lambda: Dropout(1.5), r"dropout p must be in \[0, 1\], got 1.5"),
        (lambda: Dropout(-0.1, "hold"), r"dropout p must be in \[0, 1\], got -0.1"),
        (lambda: BurstDropout(1.0, 5.0), r"burst p must be in \[0, 1\), got 1.0"),
        (lambda: BurstDropout(-0.2, 5.0), r"burst p must be in \[0, 1\), got -0.2"),
        (lambda: Jitter(-1.0), r"jitter sigma must be >= 0, got -1.0"),
        (lambda: ConfidenceWeighting(-0.5), r"confidence sigma must be >= 0, got -0.5"),
        (lambda: Jitter(float("nan")), r"jitter sigma must be finite, got nan"),
        (lambda: Jitter("0.1"), r"jitter sigma must be a number, got '0.1'"),  # type: ignore[arg-type]  # deliberately
        (lambda: Dropout(True), r"dropout p must be a number, got True"),
        (lambda: Bias(float("inf")), r"bias b must be finite"),
        (lambda: Dropout(0.3, "mean"), r"unknown dropout rule 'mean'; rules are zero, hold, mask"),
        (lambda: BurstDropout(0.3, 5.0, "avg"), r"unknown dropout rule 'avg'; rules are zero, ho"),
        (lambda: BurstDropout(0.3, 0.5), r"burst length must be a finite number >= 1, got 0.5"),
        (lambda: BurstDropout(0.3, float("inf")), r"burst length must be a finite number >= 1"),
        (lambda: BurstDropout(0.9, 1.0), r"p=0.9 with length=1.0 .* use length >= p / \(1 - p\)"),
        (lambda: Bias(0.1, "hands"), r"unknown keypoint group 'hands'; groups are feet, arms"),
        (lambda: Composite((Jitter(0.1),)), r"at least two parts"),
    ],
)
def test_bad_parameters(make, pattern):
    with pytest.raises(PosekitError, match=pattern):
        make()


def test_group_missing_from_env():
    Bias(0.1, "arms").check(keypoint_spec("Humanoid-v5"))  # fine
    for env_id, groups in (("Walker2d-v5", "feet"), ("Hopper-v5", "feet")):
        with pytest.raises(PosekitError) as err:
            Bias(0.1, "arms").check(keypoint_spec(env_id))
        message = str(err.value)
        assert "'arms'" in message and env_id in message and groups in message
    with pytest.raises(PosekitError, match="'arms' for Walker2d-v5"):
        parse("jitter sigma=0.1 + bias-arms b=0.1").check(WALKER)
