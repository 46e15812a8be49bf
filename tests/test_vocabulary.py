"""The vocabularies as types: a member is its text in every file the suite writes and reads, and the source
compares against members, never against their text."""

import io
import json
import re
from pathlib import Path

import pandas as pd
import pytest
import yaml

from rigval.estimator.pose.losses import Loss
from rigval.estimator.image.spots import REJECTING, SpotFlag
from rigval.estimator.statuses import ResectionStatus, TrackStatus
from rigval.history.store import RunKind
from rigval.history.trend import Recommendation
from rigval.metrology.camera_check import CameraState
from rigval.metrology.decision import Outcome, Rule
from rigval.metrology.error_sources import Basis
from rigval.metrology.prediction_check import Agreement
from rigval.vocabulary import Vocabulary

VOCABULARIES = (Outcome, Rule, ResectionStatus, TrackStatus, Loss, Basis, CameraState, Agreement, Recommendation,
                RunKind)
SOURCE = Path(__file__).resolve().parents[1] / "validate"


@pytest.mark.parametrize("vocabulary", VOCABULARIES, ids=lambda v: v.__name__)
def test_a_member_is_its_text_in_json_csv_yaml_and_as_a_key(vocabulary):
    for member in vocabulary:
        text = member.value
        assert member == text and str(member) == text and f"{member}" == text and repr(member) == repr(text)
        assert {text: 1}[member] == 1 and {member: 1}[text] == 1          # keys from old files find members
        assert json.loads(json.dumps({"x": member})) == {"x": text}
        assert yaml.safe_load(yaml.safe_dump({"x": member})) == {"x": text}
        csv = io.StringIO()
        pd.DataFrame({"x": [member]}).to_csv(csv, index=False)
        back = pd.read_csv(io.StringIO(csv.getvalue()), dtype=str)["x"]
        assert back.iloc[0] == text and (back == member).all()
        assert vocabulary(text) is member


def test_parsing_a_word_outside_a_vocabulary_names_the_words_it_has():
    with pytest.raises(ValueError, match="'conform' is not a Outcome; expected one of 'conforms', 'does not conform'"):
        Outcome.parse("conform")


def test_the_spot_flags_are_bits_and_the_rejecting_ones_are_named():
    values = [int(f) for f in SpotFlag]
    assert values == [1 << i for i in range(len(values))]
    assert REJECTING == int(SpotFlag.SATURATED | SpotFlag.TRUNCATED | SpotFlag.ELONGATED | SpotFlag.TOO_LARGE
                            | SpotFlag.TOO_SMALL | SpotFlag.NOT_FOUND | SpotFlag.BLENDED | SpotFlag.NOT_PREDICTED
                            | SpotFlag.BLOOMED)
    assert not REJECTING & (SpotFlag.CLIPPED | SpotFlag.FIT_FAILED)


def test_no_module_compares_against_the_text_of_a_member():
    """Outside a vocabulary's definition no ``== "converged"``, ``!= "lost"``, ``in ("conforms", ...)``: a
    renamed member would leave such a literal silently false."""
    words = {m.value for v in VOCABULARIES for m in v} - {"test", "check", "measured", "stated"}
    literal = "|".join(re.escape(w) for w in sorted(words, key=len, reverse=True))
    compare = re.compile(rf"""(==|!=|\bin\b)\s*\(?\s*["']({literal})["']|["']({literal})["']\s*(==|!=)""")
    found = []
    for path in SOURCE.rglob("*.py"):
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            if compare.search(line) and not line.lstrip().startswith("#"):
                found.append(f"{path.relative_to(SOURCE)}:{n}: {line.strip()}")
    assert not found, "\n".join(found)


def test_every_vocabulary_derives_from_the_one_base():
    assert all(issubclass(v, Vocabulary) for v in VOCABULARIES)
