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


def test_a_failed_run_leaves_no_folder_it_made(tmp_path):
    """An output folder (and its parents) made for the staged files is removed again when the
    run fails; one that was there before stays."""
    (tmp_path / "was").mkdir()
    with pytest.raises(RuntimeError):
        with StagedOutputs() as out:
            out.write_text(tmp_path / "new" / "deeper" / "a.txt", "A")
            out.write_text(tmp_path / "was" / "b.txt", "B")
            raise RuntimeError("boom")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["was"]
    assert list((tmp_path / "was").iterdir()) == []


def test_outputs_get_the_usual_file_mode_not_the_temporaries_0600(tmp_path):
    import os
    import stat

    from core.outputs import atomic_write_text

    mask = os.umask(0o022)
    try:
        with StagedOutputs() as out:
            out.write_text(tmp_path / "new.txt", "x")
        atomic_write_text(tmp_path / "atomic.txt", "y")
        (tmp_path / "kept.txt").write_text("old")
        os.chmod(tmp_path / "kept.txt", 0o640)
        with StagedOutputs() as out:
            out.write_text(tmp_path / "kept.txt", "new")
    finally:
        os.umask(mask)
    mode = lambda name: stat.S_IMODE(os.stat(tmp_path / name).st_mode)  # noqa: E731
    assert mode("new.txt") == 0o644 and mode("atomic.txt") == 0o644
    assert mode("kept.txt") == 0o640 and (tmp_path / "kept.txt").read_text() == "new"


def test_an_output_that_is_a_folder_is_an_input_error_and_nothing_is_moved(tmp_path):
    from core.errors import InputError

    (tmp_path / "a.txt").write_text("old")
    (tmp_path / "folder").mkdir()
    with pytest.raises(InputError, match="folder"):
        with StagedOutputs() as out:
            out.write_text(tmp_path / "a.txt", "new")
            out.write_text(tmp_path / "folder", "x")
    assert (tmp_path / "a.txt").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "folder"]
    assert list((tmp_path / "folder").iterdir()) == []


def test_a_destination_that_becomes_a_folder_before_the_rename_leaves_nothing_behind(tmp_path):
    from core.errors import InputError

    (tmp_path / "a.txt").write_text("old")
    with pytest.raises(InputError, match=str(tmp_path / "b.txt")):
        with StagedOutputs() as out:
            out.write_text(tmp_path / "a.txt", "new")
            out.write_text(tmp_path / "b.txt", "x")
            (tmp_path / "b.txt").mkdir()
    assert (tmp_path / "a.txt").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.txt"]


def test_an_output_folder_that_cannot_be_made_is_an_input_error(tmp_path):
    from core.errors import InputError

    (tmp_path / "file").write_text("not a folder")
    with pytest.raises(InputError, match="cannot write"):
        with StagedOutputs() as out:
            out.write_text(tmp_path / "file" / "sub" / "x.txt", "x")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_an_output_folder_that_is_a_file_is_named_as_a_file(tmp_path):
    # ``--out DIR`` where DIR is a file: the message names DIR and says it is a file (mkdir
    # alone said "File exists" of texture.png).
    from core.errors import InputError

    (tmp_path / "out").write_text("a file")
    with pytest.raises(InputError, match="it is a file, not a folder") as caught:
        with StagedOutputs() as out:
            out.write_text(tmp_path / "out" / "texture.png", "x")
    assert caught.value.source == str(tmp_path / "out")
    assert (tmp_path / "out").read_text() == "a file"
