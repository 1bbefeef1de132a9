"""The measured tables of docs/*.md are those of benchmarks/results/*.json (python -m benchmarks.docs)."""
import json
import re
import shutil

from benchmarks import docs


def test_docs_tables_are_rendered_from_the_results():
    assert docs.stale() == [], "run: python -m benchmarks.docs"


def test_every_marked_table_has_a_renderer_and_every_renderer_is_used():
    used = set()
    for f in docs.DOCS.glob("*.md"):
        used.update(m["name"] for m in docs._BLOCK.finditer(f.read_text()))
    assert used == set(docs.TABLES)


def test_a_changed_result_makes_its_doc_stale(tmp_path):
    results = tmp_path / "results"
    shutil.copytree(docs.RESULTS, results)
    mesh = results / "fem_mesh_study.json"
    study = json.loads(mesh.read_text())
    study["rows"][0]["seconds"] = 99.04
    mesh.write_text(json.dumps(study))
    assert [f.name for f in docs.stale(docs.DOCS, results)] == ["fem.md"]
    fem = tmp_path / "docs" / "fem.md"
    fem.parent.mkdir()
    fem.write_text(docs.render((docs.DOCS / "fem.md").read_text(), results))
    assert "| 99.0 |" in fem.read_text() and docs.stale(fem.parent, results) == []


#: a commit hash: 7 to 40 hexadecimal digits, at least one a–f and one 0–9
COMMIT = re.compile(r"\b(?=[0-9a-f]*[a-f])(?=[0-9a-f]*[0-9])[0-9a-f]{7,40}\b")
#: a load average: "load 9–12", "load average 11.8", "a load of 7"; not a force ("limit load 367 kPa")
LOAD = re.compile(r"\bloads?(?:[ -]averages?)?(?: of)?(?: about| around)?\s*[~≈]?\s*\d[\d.]*"
                  r"(?:\s*[–-]\s*\d[\d.]*)?(?![\d.]|\s*(?:[kM]?Pa|[kM]?N\b|%))", re.I)


def provenance_in_prose(text: str) -> list[str]:
    """The commit hashes and load averages of ``text`` outside its rendered blocks."""
    prose = docs._BLOCK.sub("", text)
    return [m.group(0) for pattern in (COMMIT, LOAD) for m in pattern.finditer(prose)]


def test_docs_prose_holds_no_commit_hash_or_load_average():
    # they belong in the result JSON and reach the page through a rendered block (provenance)
    found = {f.name: provenance_in_prose(f.read_text()) for f in [*docs.DOCS.glob("*.md"), docs.ROOT / "README.md"]}
    assert {name: hits for name, hits in found.items() if hits} == {}


def test_the_prose_check_finds_hashes_and_loads_but_not_forces_or_rendered_blocks():
    text = ("the tree of commit fec0944 (`c5e1d38`), at load 9–12, load average 11.8 at the start, a load of 7;\n"
            "limit load 367 kPa, a load of 2.5 MN, load–settlement curves, 1234567 steps, the loaded machine\n"
            "<!-- table: provenance -->\n| `x.json` | `fec0944` | 7.0–13.7 |\n<!-- end: provenance -->\n")
    assert provenance_in_prose(text) == ["fec0944", "c5e1d38", "load 9–12", "load average 11.8", "load of 7"]


def test_provenance_lists_every_result_file_a_page_reads_or_names(tmp_path):
    results = tmp_path / "results"
    shutil.copytree(docs.RESULTS, results)
    (results / "named_only.json").write_text(json.dumps({"runs": [{"commit": "abc1234", "machine": {
        "load_average": [3.04, 1, 1]}}, {"commit": "abc1234", "load_average_before": [5.0, 1, 1]}]}))
    page = ("`named_only.json` is named here.\n<!-- table: fem_domain -->\n<!-- end: fem_domain -->\n"
            "<!-- table: provenance -->\n<!-- end: provenance -->\n")
    out = docs.render(page, results)
    assert "| `named_only.json` | `abc1234` | 3.0–5.0 | — |" in out
    assert "| `feature_costs.json` |" in out  # read by the fem_domain renderer, not named in the prose
