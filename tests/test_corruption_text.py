"""The text form of a condition: round trips, and parse() failing only with PosekitError."""

from __future__ import annotations

import re

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from posekit.corruption import (
    FAMILIES,
    GROUPS,
    RULES,
    Clean,
    Composite,
    compose,
    known_names,
    parse,
)
from posekit.corruption.bias import Bias
from posekit.corruption.burst import BurstDropout
from posekit.corruption.confidence import ConfidenceWeighting
from posekit.corruption.dropout import Dropout
from posekit.corruption.jitter import Jitter
from posekit.errors import PosekitError

#: every registered family's examples (each family gives one for every name it writes),
#: edge values, and compositions
EVERY_FAMILY = [
    Clean(),
    *(parse(text) for cls in FAMILIES.values() for text in cls.examples),
    Jitter(0.0),
    *(Dropout(p, rule) for rule in RULES for p in (0.0, 1.0)),
    BurstDropout(0.0, 1.0),
    *(Bias(b, group) for group in GROUPS for b in (0.05, -0.1, 0.0)),
    compose(Jitter(0.05), Dropout(0.3, "masked")),
    compose(Jitter(1e-3), Dropout(0.3, "hold"), Bias(0.1, "arms")),
    compose(ConfidenceWeighting(0.2), BurstDropout(0.2, 3.0, "masked"), Jitter(0.01)),
]


def test_every_name_a_family_writes_has_an_example_of_that_family():
    for cls in FAMILIES.values():
        assert cls.examples and all(type(parse(text)) is cls for text in cls.examples)
    written = {text.split()[0] for cls in FAMILIES.values() for text in cls.examples}
    assert written == set(known_names())


@pytest.mark.parametrize("corruption", EVERY_FAMILY, ids=str)
def test_round_trip_every_family(corruption):
    text = corruption.text()
    assert parse(text) == corruption
    assert parse(text).text() == text
    assert str(corruption) == text


@pytest.mark.parametrize(
    "text, expected",
    [
        ("clean", Clean()),
        ("dropout-zero p=0.3", Dropout(0.3, "zero")),
        ("dropout-hold p=0.3", Dropout(0.3, "hold")),
        ("dropout-masked p=1", Dropout(1.0, "masked")),
        ("jitter sigma=0.05", Jitter(0.05)),
        ("jitter sigma=1e-3", Jitter(0.001)),
        ("confidence sigma=0.1", ConfidenceWeighting(0.1)),
        ("burst-hold length=5 p=0.3", BurstDropout(0.3, 5.0, "hold")),
        ("bias-feet b=-0.05", Bias(-0.05, "feet")),
        ("bias-arms b=0.1", Bias(0.1, "arms")),
        (
            "jitter sigma=0.05 + dropout-masked p=0.3",
            Composite((Jitter(0.05), Dropout(0.3, "masked"))),
        ),
        (
            "  jitter   sigma=0.05\t+\ndropout-hold  p=0.3 ",
            compose(Jitter(0.05), Dropout(0.3, "hold")),
        ),
    ],
)
def test_parse_known_texts(text, expected):
    assert parse(text) == expected


def test_text_forms():
    assert Dropout(0.3, "zero").text() == "dropout-zero p=0.3"
    assert compose(Jitter(0.05), Dropout(0.3, "masked")).text() == (
        "jitter sigma=0.05 + dropout-masked p=0.3"
    )
    assert BurstDropout(0.3, 5, "masked").text() == "burst-masked p=0.3 length=5.0"
    assert Bias(0.05, "feet").text() == "bias-feet b=0.05"
    assert Clean().text() == "clean"


@pytest.mark.parametrize(
    "text, pattern",
    [
        ("", r"empty condition; write 'clean'"),
        ("   ", r"empty condition"),
        (
            "dropout-mean p=0.3",
            # every registered family, from the registry (a new family adds its names)
            r"unknown corruption 'dropout-mean'.*known: clean, "
            + re.escape(", ".join(known_names()))
            + "$",
        ),
        ("bias-hands b=0.1", r"unknown corruption 'bias-hands'.*bias-feet, bias-arms"),
        ("clean + jitter sigma=0.1", r"unknown corruption 'clean'"),
        ("jitter", r"jitter in 'jitter' needs sigma=NUMBER"),
        ("burst-zero p=0.3", r"needs length=NUMBER"),
        ("jitter sigma=abc", r"sigma='abc' in 'jitter sigma=abc' is not a number"),
        ("jitter sigma=nan", r"sigma='nan' .* must be finite"),
        ("jitter sigma=1e400", r"must be finite"),
        ("jitter sigma=0.1 +", r"empty part"),
        ("+ jitter sigma=0.1", r"empty part"),
        ("jitter sigma=0.1 + + dropout-zero p=0.1", r"empty part"),
        ("dropout-zero q=0.3", r"bad parameter 'q=0.3' for dropout-zero .* it takes p=NUMBER"),
        ("dropout-zero 0.3", r"bad parameter '0.3' for dropout-zero"),
        ("dropout-zero p=0.3 p=0.2", r"parameter p given twice"),
        ("dropout-zero p=1.5", r"dropout p must be in \[0, 1\], got 1.5"),
        ("burst-hold p=1 length=5", r"burst p must be in \[0, 1\), got 1.0"),
        ("jitter sigma=-1", r"jitter sigma must be >= 0, got -1.0"),
    ],
)
def test_bad_condition_text(text, pattern):
    with pytest.raises(PosekitError, match=pattern):
        parse(text)


def test_non_string():
    with pytest.raises(PosekitError, match="a condition must be a string, got 3"):
        parse(3)  # type: ignore[arg-type]  # not a string, deliberately


# --- hypothesis -------------------------------------------------------------------------

finite = st.floats(allow_nan=False, allow_infinity=False)
probability = st.floats(0.0, 1.0)

single = st.one_of(
    st.builds(Jitter, finite.map(abs)),
    st.builds(ConfidenceWeighting, finite.map(abs)),
    st.builds(Dropout, probability, st.sampled_from(RULES)),
    st.builds(Bias, finite, st.sampled_from(GROUPS)),
    st.tuples(st.floats(0.0, 0.99), st.floats(1.0, 1e6), st.sampled_from(RULES)),
)


def build(part):
    if isinstance(part, tuple):  # burst parameters: only those with onset <= 1 are valid
        p, length, rule = part
        assume(p / (length * (1.0 - p)) <= 1.0)
        return BurstDropout(p, length, rule)
    return part


@settings(max_examples=200, deadline=None)
@given(st.lists(single, min_size=0, max_size=4))
def test_round_trip_generated(parts):
    corruption = compose(*(build(p) for p in parts))
    text = corruption.text()
    assert parse(text) == corruption
    assert parse(text).text() == text


TOKENS = [
    "clean",
    "jitter",
    "confidence",
    "dropout-zero",
    "dropout-hold",
    "dropout-masked",
    "burst-zero",
    "burst-hold",
    "burst-masked",
    "bias-feet",
    "bias-arms",
    "bias-hands",
    "dropout",
    "dropout-",
    "+",
    "++",
    "=",
    "p=",
    "=0.3",
    "p==0.3",
    "p=0.3",
    "p=1",
    "p=1.5",
    "p=-0.0",
    "p=nan",
    "p=1_0",
    "p=0x1",
    "sigma=1e-3",
    "sigma=0.05",
    "sigma=-1",
    "sigma=nan",
    "sigma=inf",
    "sigma=1e400",
    "sigma=",
    "length=5",
    "length=0.5",
    "length=1e308",
    "b=0.1",
    "b=-inf",
    "nan",
    "inf",
    "0.3",
    "\t",
    "\n",
    "é",
    "\x00",
]

NAMES = TOKENS[:12]
PARAMS = [t for t in TOKENS if "=" in t]
noise = st.text(alphabet=st.characters(codec="utf-8"), max_size=6)
token = st.one_of(st.sampled_from(TOKENS), noise)
# free-form token soup, or near-valid structure: parts of a name and some parameters
soup = st.builds(
    lambda tokens, sep: sep.join(tokens),
    st.lists(token, max_size=8),
    st.sampled_from([" ", "", "  ", "+"]),
)
part = st.builds(
    lambda name, params: " ".join([name, *params]),
    st.sampled_from(NAMES),
    st.lists(st.sampled_from(PARAMS), max_size=3),
)
structured = st.builds(" + ".join, st.lists(part, min_size=1, max_size=3))


@settings(max_examples=200, deadline=None)
@given(st.one_of(soup, structured))
def test_any_text_parses_and_round_trips_or_raises_posekit_error(text):
    try:
        corruption = parse(text)
    except PosekitError:
        return
    again = parse(corruption.text())
    assert again == corruption
    assert again.text() == corruption.text()


def test_the_package_exports_every_registered_family():
    import posekit.corruption as package

    for cls in FAMILIES.values():
        assert cls.__name__ in package.__all__ and getattr(package, cls.__name__) is cls
