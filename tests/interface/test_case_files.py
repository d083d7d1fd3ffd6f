"""Each way reading a case file can fail gives its own one-line message naming the file
(config.read_yaml_file and the value checks; docs/inputs.md "Reading files" and "Values").

The corpus test (test_malformed_corpus) covers the same ground through the CLI but is too slow
for the mutation subsets. This file is the fast, direct version: one test per message.
"""
from __future__ import annotations

import builtins
import math
import os

import pytest

from kinetic_bvp.io import config

GOOD = "scene: incline\ninclination_deg: 25\nholdup: 5\n"


def _read(path):
    with pytest.raises(config.CaseError) as err:
        config.load_cases(path)
    msg = str(err.value)
    assert str(path) in msg and "\n" not in msg.strip(), msg
    return msg


def test_a_good_file_reads(tmp_path):
    p = tmp_path / "ok.yaml"
    p.write_text(GOOD, encoding="utf-8")
    (case,) = config.load_cases(p)
    assert (case["inclination_deg"], case["holdup"], case["name"]) == (25, 5.0, "ok")


def test_missing_file_and_folder(tmp_path):
    assert "does not exist" in _read(tmp_path / "nope.yaml")
    assert "is a folder" in _read(tmp_path)


def test_a_pipe_is_refused_without_reading_it(tmp_path):
    fifo = tmp_path / "pipe.yaml"
    os.mkfifo(fifo)
    assert "not a regular file" in _read(fifo)


def test_an_unreadable_file(tmp_path, monkeypatch):
    """As root every file is readable, so the OS error is made by a patched open()."""
    p = tmp_path / "locked.yaml"
    p.write_text(GOOD, encoding="utf-8")
    real_open = builtins.open

    def deny(file, *a, **k):
        if str(file) == str(p):
            raise PermissionError(13, "Permission denied", str(file))
        return real_open(file, *a, **k)
    monkeypatch.setattr(builtins, "open", deny)
    assert "cannot be read: Permission denied" in _read(p)


def test_too_large_not_utf8_and_binary(tmp_path):
    big = tmp_path / "big.yaml"
    big.write_bytes(b"#" * (config.MAX_FILE_BYTES + 1))
    assert f"more than {config.MAX_FILE_BYTES} bytes" in _read(big)
    exact = tmp_path / "exact.yaml"                          # exactly at the limit: read
    exact.write_bytes(GOOD.encode() + b"#" * (config.MAX_FILE_BYTES - len(GOOD)))
    assert len(config.load_cases(exact)) == 1
    latin = tmp_path / "latin.yaml"
    latin.write_bytes(GOOD.encode() + b"description: caf\xe9\n")
    msg = _read(latin)
    assert "not UTF-8" in msg and f"byte {len(GOOD) + 16}" in msg
    nul = tmp_path / "nul.yaml"
    nul.write_bytes(GOOD.encode() + b"\x00")
    assert "NUL bytes" in _read(nul)


def test_invalid_yaml_names_the_line(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text(GOOD + "holdup: [1, 2\n", encoding="utf-8")
    msg = _read(p)
    assert "not valid YAML" in msg and "line" in msg


@pytest.mark.parametrize("value", [".nan", ".inf", "-.inf", "true", "'five'"])
def test_a_value_that_is_not_a_finite_number(tmp_path, value):
    p = tmp_path / "v.yaml"
    p.write_text(f"scene: incline\ninclination_deg: 25\nholdup: {value}\n", encoding="utf-8")
    msg = _read(p)
    assert "holdup = " in msg and "must be a finite number" in msg, msg


def test_values_in_a_hold_up_list_are_each_checked(tmp_path):
    p = tmp_path / "l.yaml"
    p.write_text("scene: incline\ninclination_deg: 25\nholdup: [5, -1]\n", encoding="utf-8")
    assert "holdup = -1 is out of range" in _read(p)
    p.write_text("scene: incline\ninclination_deg: 25\nholdup: [5, 6.5]\n", encoding="utf-8")
    cases = config.load_cases(p)
    assert [c["holdup"] for c in cases] == [5.0, 6.5] and [c["id"] for c in cases] == ["holdup_5", "holdup_6.5"]
    assert all(math.isclose(c["restitution"], 0.6) for c in cases)
