"""The stage table: a graph in dependency order whose declared sections are the ones hashed."""
import dataclasses
from pathlib import Path

from pipeline import config as cfg
from pipeline import stages
from pipeline.run_dir import RunDirectory, RunOptions


def upstream(name: str) -> set[str]:
    """``name`` and every stage it reads from, directly or not."""
    seen, todo = set(), [name]
    while todo:
        s = todo.pop()
        if s not in seen:
            seen.add(s)
            todo += stages.STAGES[s].inputs
    return seen


def test_the_table_is_a_graph_in_dependency_order():
    order = list(stages.STAGES)
    assert order == list(stages.STAGE_ORDER)
    for name, stage in stages.STAGES.items():
        assert stage.name == name
        for source in stage.inputs:
            assert order.index(source) < order.index(name), (name, source)
        assert callable(stage.function) and callable(stage.run) and stage.outputs


#: for each configuration section, changes of one field each (several where fields feed different stages);
#: a callable gets the material's section
CHANGES = {
    "contact": [{"young": 9e8}],
    "sizes": [{"r_max": lambda s: 1.1 * s.r_max}],
    "sample": [{"p0": 2.5e5}, {"seed": 7}, {"target_void_ratio": 0.8}],
    "loading": [{"damping": 0.3}],
    "paths": [{"meridian": ("CD",)}, {"deviatoric_b": (0.0, 0.5)}, {"calibration_p0": (2e5,)}],
    "replicates": [{"seeds": 2}],
    "fit": [{"criteria": ("MC", "DP")}],
    "fem": [{"width": lambda s: 1.5 * s.width}],
    "lab": [{"cd_curves": (cfg.LabCurve(p0=1e5, file="no-such.csv"),)}, {"void_ratio": 0.8}],
    "calibrate": [{"batch": 4}],
}


def test_each_stage_hash_covers_exactly_the_sections_the_table_declares(tmp_path):
    base = cfg.load("chende")

    def hashes(config):
        d = RunDirectory(config, RunOptions(out=Path(tmp_path)))
        return {name: stage.hash(d) for name, stage in stages.STAGES.items()}

    before = hashes(base)
    for section, changes in CHANGES.items():
        changed = set()
        for change in changes:
            current = getattr(base, section)
            change = {k: v(current) if callable(v) else v for k, v in change.items()}
            after = hashes(base.replace(section, **change))
            changed |= {name for name in before if after[name] != before[name]}
        declared = {name for name in stages.STAGES if any(section in stages.STAGES[s].sections
                                                          for s in upstream(name))}
        if section == "replicates":  # more seeds add samples: the first sample and its calibration CDs stay
            declared -= {"sample", "calibration"}
        assert changed == declared, section


def test_the_dispatch_is_the_table(tmp_path, monkeypatch):
    seen = []
    run = stages.Run(cfg.load("chende"), RunOptions(out=tmp_path, quiet=True))
    for name, stage in stages.STAGES.items():
        monkeypatch.setitem(stages.STAGES, name, dataclasses.replace(stage, run=lambda r, n=name: seen.append(n)))
        run.run(name)
    assert seen == list(stages.STAGES)
