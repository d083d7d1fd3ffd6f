"""One Status enum for every scene and study (issue 13): its members read and write as the strings
summary.json has always held, and every outcome the code can produce is one of them."""
import json
import re
from pathlib import Path

import pytest

from kinetic_bvp.status import MEANINGS, Status

PKG = Path(__file__).resolve().parents[2] / "kinetic_bvp"


@pytest.mark.parametrize("s", list(Status))
def test_a_member_is_its_string_in_json_formatting_and_back(s):
    assert s == s.value and json.loads(json.dumps({"outcome": s}))["outcome"] == s.value
    assert f"{s}" == str(s) == s.value and f"{s:>20}".strip() == s.value
    assert Status(s.value) is s
    assert MEANINGS[s] and s.meaning == MEANINGS[s]


def test_only_results_are_ok():
    assert {s for s in Status if s.ok} == {Status.CONVERGED, Status.AT_BOUND}


def test_every_outcome_the_package_assigns_is_a_member():
    # outcome=..., .outcome = ..., Solution.failure(theta, solver, ...) written as a literal string
    # anywhere in the package would bypass the enum; all must be Status members
    pat = re.compile(r"""(?:outcome\s*=\s*|\.failure\([^,]+,\s*[^,]+,\s*)["']([a-z_]+)["']""")
    found = {m.group(1) for f in PKG.rglob("*.py") for m in pat.finditer(f.read_text())}
    assert found <= {s.value for s in Status}, found - {s.value for s in Status}
