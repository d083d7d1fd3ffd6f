"""docs/tutorial.md runs as written: its python blocks, in order, as one script (issue 13, item 8).

It runs in a scratch folder with ``configs`` linked in, so the tutorial's ``output/tutorial``
lands there and not in the repository."""
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_tutorial_runs(tmp_path):
    text = (ROOT / "docs" / "tutorial.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) == 5
    script = tmp_path / "tutorial.py"
    script.write_text("\n".join(blocks), encoding="utf-8")
    os.symlink(ROOT / "configs", tmp_path / "configs")
    env = dict(os.environ, MPLBACKEND="Agg")
    r = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True,
                       timeout=600, env=env)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    assert "converged" in r.stdout and "sweep: 3 computed" in r.stdout
    assert (tmp_path / "output" / "tutorial" / "holdup10_profiles.png").stat().st_size > 10_000
    assert (tmp_path / "output" / "tutorial" / "sweep" / "results.csv").exists()
