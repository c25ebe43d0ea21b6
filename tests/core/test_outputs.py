import pathlib

import pytest

from core.outputs import StagedOutputs


def test_staged_outputs_appear_together(tmp_path):
    with StagedOutputs() as out:
        out.write_text(tmp_path / "a.txt", "A")
        out.write_json(tmp_path / "sub" / "b.json", {"b": 1})
        assert not (tmp_path / "a.txt").exists()
    assert (tmp_path / "a.txt").read_text() == "A"
    assert (tmp_path / "sub" / "b.json").read_text().strip() == '{\n  "b": 1\n}'


def test_failed_run_leaves_previous_results_and_no_temporaries(tmp_path):
    (tmp_path / "a.txt").write_text("old")
    with pytest.raises(RuntimeError):
        with StagedOutputs() as out:
            out.write_text(tmp_path / "a.txt", "new")
            raise RuntimeError("boom")
    assert (tmp_path / "a.txt").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]
