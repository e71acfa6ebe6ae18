"""docs/laws.md and docs/scenarios.md hold tables generated from the declarations (issue 26
item 3: "docs/laws.md and docs/scenarios.md generated from the declarations and checked by
a test"): the law table (ilc.laws.LAWS), every law option with its default, unit, range and
meaning (the fields of its options dataclass), every scenario key."""

import dataclasses

import pytest

from ilc.laws import LAWS, NOILCOptions, PDOptions
from sim.scenario import docs_tables


@pytest.mark.parametrize("doc", sorted({doc for doc, _ in docs_tables.TABLES}))
def test_the_committed_tables_are_the_generated_ones(doc):
    text = (docs_tables.ROOT / doc).read_text()
    assert docs_tables.regenerate(text, doc) == text, (
        f"{doc}'s generated tables are out of date: run {docs_tables.COMMAND}"
    )


def test_every_law_and_every_option_default_is_in_the_laws_doc():
    text = (docs_tables.ROOT / "docs" / "laws.md").read_text()
    for name, law in LAWS.items():
        assert f"| `{name}` | {law.what}" in text, name
        assert f"### `{name}`: `{law.options.__name__}`" in text, name
        for f in dataclasses.fields(law.options):
            assert f"| `{f.name}` |" in text, (name, f.name)
    # two defaults written out as a scenario file writes them (the declarations: PDOptions'
    # D matrix of ArimotoLaw's docstring, NormOptimalLaw's r = 1e-3 per input)
    assert "| `gamma_d` | `[[0.5, 0, 0], [0, 0.2, 0.5]]` |" in text
    assert PDOptions().gamma_d == ((0.5, 0.0, 0.0), (0.0, 0.2, 0.5))
    assert "| `r` | `[0.001, 0.001]` | (s/m)^2, (s/rad)^2 | [0, 1e6] |" in text
    assert NOILCOptions().r == (1e-3, 1e-3)


def test_an_edited_table_is_found_stale_and_regenerated(tmp_path):
    # A default edited in the code but not in the doc: the committed text no longer matches.
    doc = "docs/laws.md"
    text = (docs_tables.ROOT / doc).read_text()
    edited = text.replace("| `lookahead_min` | `0.25` |", "| `lookahead_min` | `0.3` |")
    assert edited != text
    assert docs_tables.regenerate(edited, doc) == text
    (tmp_path / "docs").mkdir()
    for d in {d for d, _ in docs_tables.TABLES}:
        (tmp_path / d).write_text((docs_tables.ROOT / d).read_text())
    (tmp_path / doc).write_text(edited)
    assert docs_tables.stale(tmp_path) == [doc]
    # markers lost: refused, not silently skipped
    with pytest.raises(ValueError, match="markers of table 'laws'"):
        docs_tables.regenerate(text.replace("<!-- end of laws -->", ""), doc)
