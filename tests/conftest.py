"""Fixtures shared by the CLI tests."""
import signal

import pytest

from kinetic_bvp.cli import main


@pytest.fixture
def cli(capsys, monkeypatch):
    """main(argv) -> (exit code, stdout, stderr); KINETIC_BVP_DEBUG and SIGTERM restored after."""
    monkeypatch.setenv("KINETIC_BVP_DEBUG", "0")      # restored after (main --debug sets it to 1)
    handler = signal.getsignal(signal.SIGTERM)

    def run(*argv):
        capsys.readouterr()
        rc = main([str(a) for a in argv])
        out = capsys.readouterr()
        return rc, out.out, out.err
    yield run
    signal.signal(signal.SIGTERM, handler)


