"""What is imported for what (issue 13, item 6): the heap theory, the case-file checks and the
CLI's help never load CasADi or matplotlib.  Each check runs in a fresh interpreter, because this
test process has imported both long ago."""
import subprocess
import sys

import pytest

CHECK = """
import sys
{body}
heavy = sorted(m for m in ("casadi", "matplotlib") if m in sys.modules)
print(",".join(heavy) or "none")
"""


def loaded_by(body):
    r = subprocess.run([sys.executable, "-c", CHECK.format(body=body)], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip().splitlines()[-1]


@pytest.mark.parametrize("body", [
    "import kinetic_bvp.scenes.heap.theory as h; h.solve_heap(25.0, 68.0)",
    "import kinetic_bvp.io.config as c; c.load_cases('configs/heap_fig3.yaml')",
    "from kinetic_bvp.studies.runner import run_file\nimport tempfile\nassert run_file('configs/heap_fig3.yaml', "
    "tempfile.mkdtemp(), echo=lambda s: None) == 0",
    "from kinetic_bvp import cli\ntry:\n    cli.main(['--help'])\nexcept SystemExit:\n    pass",
])
def test_numpy_only_paths_load_neither_casadi_nor_matplotlib(body):
    assert loaded_by(body) == "none"


def test_a_symbolic_formula_still_builds_casadi_expressions():
    # the other side of the lazy import: once CasADi is loaded, the same formula is symbolic
    out = loaded_by("import casadi as ca\nfrom kinetic_bvp.physics import constitutive as ct\n"
                    "g = ct.radial_G_torquato(ca.SX.sym('nu')) + ct.F_factor(ca.SX.sym('G'), 0.6)\nassert isinstance(g, ca.SX), type(g)")
    assert out == "casadi"
