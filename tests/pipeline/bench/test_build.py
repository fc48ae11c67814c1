"""One operator build measured (pipeline.bench.build): a variant is named by its label."""
from __future__ import annotations

import pytest


@pytest.mark.parametrize("label, variant", [
    ("lsq", {"method": "lsq"}),
    ("mado_s3.0", {"method": "mado", "support": 3.0}),
    ("lsq_k27", {"method": "lsq", "k": 27}),
    ("lsq_k27_lists", {"method": "lsq", "k": 27, "lists_first": True}),
    ("pycompadre", {"method": "pycompadre"}),
    ("pycompadre_knn", {"method": "pycompadre", "own_search": True}),
])
def test_a_variant_is_named_by_its_label(label, variant):
    """The label is the CSVs' method column and the --methods spelling: it names one variant."""
    from pipeline.bench.build import Variant
    assert Variant.parse(label) == Variant(**variant) and Variant(**variant).label == label


@pytest.mark.parametrize("label", ["lsq_q3", "lsq_s", "lsq_k0", "lsq_knn", "lsq_s3.0_lists", "fd", "lsqq"])
def test_a_label_that_names_no_variant_is_refused(label):
    from pipeline.bench.build import Variant
    with pytest.raises(ValueError):
        Variant.parse(label)
