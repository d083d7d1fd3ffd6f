"""Fixtures shared by the CLI tests, and the suite's compile policy."""
import os
import signal

# The suite runs on CasADi's virtual machine: its many short-lived problems would spend more on
# compiling kernels than they save when the compile cache starts empty, as it does in CI (measured:
# 506 s and a missed soft limit in tests/studies/test_envelope.py, against about 490 s on the VM).
# Set before anything runs, so the CLI subprocesses inherit it; tests/bvp/test_compiled.py sets the
# mode itself and covers the compiled path.  KINETIC_BVP_COMPILE=auto pytest ... runs the suite compiled.
os.environ.setdefault("KINETIC_BVP_COMPILE", "off")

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


