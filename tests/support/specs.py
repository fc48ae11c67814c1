"""Bad specs of the toy scene, one per class of mistake: ``{name: (text, key named, fragment)}``
(the spec loader's tests and the commands' tests both go through them)."""
from __future__ import annotations

from support.toy import TOY_SPEC


BASE = TOY_SPEC


def _replace(old: str, new: str) -> str:
    assert old in BASE
    return BASE.replace(old, new)


BAD_SPECS = {
    "toml syntax": (_replace("b = 0.5", "b = = 0.5"), None, "TOML syntax"),
    "unknown top-level key": ("colour = 1\n" + BASE, "colour", "Allowed"),
    "unknown sweep key": (_replace("a = [1, 2, 4, 8]", "a = [1]\nc = [1]"), "sweep.c", "Allowed"),
    "unknown params key": (BASE + "methd = 1\n", "params.methd", "Did you mean"),
    "wrong type": (_replace("b = 0.5", 'b = "half"'), "params.b", "a number"),
    "bool for int": (_replace("a = [1, 2, 4, 8]", "a = [1, true]"), "sweep.a[1]", "an integer"),
    "float for int": (_replace("a = [1, 2, 4, 8]", "a = [1.5]"), "sweep.a[0]", "an integer"),
    "unknown choice": (_replace('"times"]', '"divide"]'), "sweep.method[1]", "'plus', 'times'"),
    "impossible value": (_replace("a = [1, 2, 4, 8]", "a = [0, 1]"), "sweep.a[0]", ">= 1"),
    "negative value": (_replace("a = [1, 2, 4, 8]", "a = [-3]"), "sweep.a[0]", ">= 1"),
    "empty sweep list": (_replace("a = [1, 2, 4, 8]", "a = []"), "sweep.a", "empty"),
    "duplicate sweep value": (_replace("a = [1, 2, 4, 8]", "a = [1, 2, 2]"), "sweep.a", "twice"),
    "duplicate int/float": (_replace("b = 0.5", "").replace("a = [1, 2, 4, 8]", "a = [1]\nb = [1, 1.0]"),
                            "sweep.b", "twice"),
    "sweep value not a list": (_replace("a = [1, 2, 4, 8]", "a = 4"), "sweep.a", "list"),
    "non-sweepable swept": (_replace("a = [1, 2, 4, 8]", 'a = [1]\ntags = [["u"]]'), "sweep.tags",
                            "cannot be swept"),
    "swept and fixed": (BASE + "a = 3\n", "params.a", "both"),
    "missing required": (_replace("a = [1, 2, 4, 8]", ""), "params.a", "required"),
    "missing name": (_replace('name = "toyrun"\n', ""), "name", "missing"),
    "bad name": (_replace('name = "toyrun"', 'name = "../evil"'), "name", "letters"),
    "unknown scene": (_replace('scene = "toy"', 'scene = "nope"'), "scene", "'toy'"),
    "scene as table": (_replace("[params]", "[scene]"), None, "[params]"),
    "scene table, no scene name": (_replace('scene = "toy"\n', "").replace("[params]", "[scene]"),
                                   "scene", 'scene = "<name>"'),
    "sweep not a table": ('name = "x"\nscene = "toy"\nsweep = 3\n[params]\na = 1\n', "sweep",
                          "table"),
    "list item bad choice": (BASE + 'tags = ["w"]\n', "params.tags", "'u', 'v'"),
    "list param not a list": (BASE + 'tags = "u"\n', "params.tags", "list"),
    "nan value": (_replace("b = 0.5", "b = nan"), "params.b", "finite"),
    "inf value": (_replace("b = 0.5", "b = -inf"), "params.b", "finite"),
    "impossible combination": (_replace("b = 0.5", "b = -1.0"), "sweep", "needs b >= 0"),
    "date value": (_replace("b = 0.5", "b = 1979-05-27"), "params.b", "a number"),
}
