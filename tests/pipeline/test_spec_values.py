"""One value of a spec checked (pipeline.spec_values): the errors read as sentences, say what is
allowed once, and spell booleans as TOML."""
from __future__ import annotations

import re

import pytest

from pipeline.spec import SpecError, parse_spec


@pytest.mark.parametrize("params, says", [
    ("output_times = [0.2, 0.1]", "must be strictly increasing; allowed: a list of integers or numbers in "
                                  "increasing order, each >= 0 (times at"),
    ("n = true", "got true (a boolean); allowed: an integer >= 4"),
    ('label = "cube"', "unknown choice 'cube'; allowed: one of false, true, 'layer', 'disk'"),
    ("moving = 1", "got 1 (an integer); allowed: true or false"),
])
def test_convection_spec_errors_read_as_sentences_and_spell_booleans_as_toml(params, says):
    """Words were missing ("a list of integers or numbers an increasing list of times"), and
    booleans must read as a spec writes them (true, false), never Python's True, False."""
    with pytest.raises(SpecError) as info:
        parse_spec(f'name = "x"\nscene = "convection"\n[params]\n{params}\n', path="e.toml")
    msg = str(info.value)
    assert says in msg, msg
    assert not re.search(r"\b(True|False)\b", msg), msg


@pytest.mark.parametrize("params, says", [
    ('targets = ["fq"]', "; allowed: a list of strings naming targets such as 'fx'"),
    ('function = "cos"', "unknown function 'cos'; allowed: a string 'sinsin' or 'poly:D' (D a whole number"),
])
def test_derivatives_spec_errors_say_what_is_allowed_once_and_in_words(params, says):
    with pytest.raises(SpecError) as info:
        parse_spec(f'name = "x"\nscene = "derivatives"\n[params]\n{params}\n', path="e.toml")
    msg = str(info.value)
    assert says in msg and msg.count("; allowed:") == 1, msg
