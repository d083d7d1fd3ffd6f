"""Output guarantees of kinetic_bvp.io.files (docs/inputs.md, "Output"): the messages of a bad output
folder or file, the mode of a written file, no temporary file left by a failed write, the file
format of a saved figure, and the temporary files of live processes kept.

Each test names the mutant of the mutation run (docs/mutation.md, "io.py") that it was written
against; every one fails with that mutant planted.
"""
import os
import stat
import subprocess

import pytest

from _procs import running
from kinetic_bvp.io import files as kio


def _tmp_files(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


# --------------------------------------------------------------------------- prepare_output_dir
def test_an_empty_output_option_is_refused():
    """-o "" would otherwise be the current folder (mutant: the raise removed)."""
    with pytest.raises(kio.OutputError, match=r"^-o is empty: give an output folder$"):
        kio.prepare_output_dir("")
    with pytest.raises(kio.OutputError, match=r"^--out is empty"):
        kio.prepare_output_dir("", option="--out")


def test_an_output_folder_that_cannot_be_created_says_why(tmp_path):
    """A name longer than the file system allows (mutant: the raise removed, which then reports
    the folder as 'not writable' instead of the reason)."""
    bad = tmp_path / ("x" * 300) / "sub"
    with pytest.raises(kio.OutputError) as ei:
        kio.prepare_output_dir(bad)
    msg = str(ei.value)
    assert msg.startswith("-o ") and "cannot create the folder: File name too long" in msg
    assert msg.endswith("File name too long") and "..." in msg     # the long path is shortened
    assert not list(tmp_path.iterdir())


def test_an_output_folder_that_is_not_writable_is_refused(tmp_path, monkeypatch):
    """os.access is monkeypatched: as root every folder is writable (mutant: the raise removed)."""
    seen = []

    def no_access(path, mode):
        seen.append((str(path), mode))
        return False
    monkeypatch.setattr(kio.os, "access", no_access)
    with pytest.raises(kio.OutputError, match=r"^-o .*out: the folder is not writable$"):
        kio.prepare_output_dir(tmp_path / "out")
    assert seen == [(str(tmp_path / "out"), os.W_OK | os.X_OK)]


# --------------------------------------------------------------------------- atomic_write_bytes
def test_a_file_below_a_file_is_refused_with_the_folder_named(tmp_path):
    """The parent folder cannot be created because a file has its name (mutant: the raise removed,
    which leaves a bare NotADirectoryError from mkstemp)."""
    (tmp_path / "f").write_text("x")
    with pytest.raises(kio.OutputError, match=r"^cannot create the folder .*f/sub: Not a directory$"):
        kio.atomic_write_json(tmp_path / "f" / "sub" / "summary.json", {"a": 1})
    assert (tmp_path / "f").read_text() == "x"


def test_a_folder_where_the_file_should_be_is_refused_and_left_alone(tmp_path):
    """(mutant: the raise removed, which gives an IsADirectoryError from the rename)."""
    (tmp_path / "results.csv").mkdir()
    (tmp_path / "results.csv" / "keep").write_text("x")
    with pytest.raises(kio.OutputError, match=r"^cannot write .*results.csv: a folder of that name exists$"):
        kio.write_csv(tmp_path / "results.csv", ["a"], [[1]])
    assert (tmp_path / "results.csv" / "keep").read_text() == "x"
    assert not _tmp_files(tmp_path)


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_a_written_file_has_the_usual_mode_and_the_umask_is_kept(tmp_path, umask):
    """mkstemp creates 0600: the file gets 0666 & ~umask, like open(); the process umask is the same
    afterwards (mutants: chmod removed (0600), 0o666 -> 0o667, the umask not restored (left at 0))."""
    old = os.umask(umask)
    try:
        kio.atomic_write_text(tmp_path / "a.txt", "x")
        kio.atomic_write_json(tmp_path / "b.json", {"a": 1})      # a second write sees the same umask
        now = os.umask(umask)
    finally:
        os.umask(old)
    assert now == umask
    for name in ("a.txt", "b.json"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == 0o666 & ~umask, name


def test_a_failed_write_raises_leaves_no_temporary_file_and_keeps_the_old_file(tmp_path, monkeypatch):
    """The rename fails (a full disk, a file system that refuses): the error reaches the caller, the
    temporary file is removed and the previous file is untouched (mutants: the unlink removed, the
    re-raise removed, which swallowed the failure)."""
    target = tmp_path / "summary.json"
    target.write_text("old\n")

    def refuse(src, dst):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(kio.os, "replace", refuse)
    with pytest.raises(OSError, match="No space left on device"):
        kio.atomic_write_json(target, {"a": 1})
    assert target.read_text() == "old\n"
    assert not _tmp_files(tmp_path)


def test_a_write_interrupted_by_a_non_oserror_cleans_up_too(tmp_path):
    """Anything raised while writing (here a str where bytes belong) removes the temporary file."""
    with pytest.raises(TypeError):
        kio.atomic_write_bytes(tmp_path / "x.bin", "not bytes")
    assert not list(tmp_path.iterdir())


def test_writing_many_files_leaks_no_file_descriptor(tmp_path):
    """A sweep writes thousands of files: the folder fsync closes its descriptor (mutant: the
    os.close of _fsync_dir removed, one descriptor lost per file)."""
    fd_dir = "/proc/self/fd"
    if not os.path.isdir(fd_dir):      # pragma: no cover - not Linux
        pytest.skip("needs /proc/self/fd")
    before = len(os.listdir(fd_dir))
    for k in range(20):
        kio.atomic_write_text(tmp_path / f"f{k}.txt", "x")
    assert len(os.listdir(fd_dir)) == before


# --------------------------------------------------------------------------- figures
@pytest.mark.parametrize("name,magic", [("fig.pdf", b"%PDF"), ("fig.png", b"\x89PNG"), ("fig.svg", b"<?xml")])
def test_a_figure_is_written_in_the_format_of_its_suffix(tmp_path, name, magic):
    """(mutant: `suffix or "png"` -> `and`, which wrote every figure as PNG)."""
    from matplotlib.figure import Figure
    fig = Figure(figsize=(1, 1))
    fig.add_subplot().plot([0, 1], [0, 1])
    kio.atomic_savefig(fig, tmp_path / name)
    assert (tmp_path / name).read_bytes().startswith(magic)
    assert [p.name for p in tmp_path.iterdir()] == [name]


# --------------------------------------------------------------------------- names
def test_a_bad_name_is_refused_naming_only_the_bad_characters():
    """(mutant: `isalnum() or c in "_.+-"` -> `and`, which listed every letter as bad)."""
    assert kio.path_part_problem("a b") == "it contains ' '"
    assert kio.path_part_problem("fig 1/25°") == "it contains ' ', '/', '°'"


# --------------------------------------------------------------------------- temporary files


def test_temporary_files_of_another_live_process_are_kept_and_it_is_not_signalled(tmp_path):
    """Another run's in-flight file (a live foreign pid) stays, and probing that pid sends no signal
    (mutants: os.kill(pid, 0) -> os.kill(pid, 1), a SIGHUP that kills the other process; the last
    `return True` of _alive -> False, which removed the live run's file)."""
    child = subprocess.Popen(["sleep", "30"])
    try:
        live = tmp_path / f".summary.json.{child.pid}.k3j2h1.tmp"
        live.write_text("in flight")
        assert kio.clean_stale_temp_files([tmp_path]) == 0
        assert live.read_text() == "in flight"
        with pytest.raises(subprocess.TimeoutExpired):
            child.wait(timeout=0.3)           # still running: no signal reached it
        assert running(child.pid)
    finally:
        child.kill()
        child.wait()
    # once it has exited its file is stale and goes
    assert kio.clean_stale_temp_files([tmp_path]) == 1 and not live.exists()
