"""Step control of natural-parameter continuation (:func:`kinetic_bvp.bvp.continuation.follow`)."""
import numpy as np

from kinetic_bvp.bvp.continuation import Path, StepControl, follow


def _walk(hold: bool, limit: float = 0.3):
    """A fake corrector that fails for any step longer than ``limit``: the steps follow tries."""
    tried = []

    def step(state, s0, s1, ds):
        tried.append(round(s1 - s0, 12))
        ok = s1 - s0 <= limit + 1e-12
        return state, None, {"success": ok, "iterations": 2, "status": "success" if ok else "max_iteration_reached"}

    res = follow(Path([0.0], [1.0]), (None, None, {}), step,
                 StepControl(first=1.0, grow=2.0, easy_iterations=4, min_step=1e-3, hold_after_rejection=hold))
    assert res.ok
    return tried


def test_the_step_after_a_rejected_one_is_not_grown():
    # 1 and 0.5 fail, 0.25 succeeds; then without the rule it doubles straight back to 0.5 and fails
    # again after every success, with it the next step stays at 0.25
    assert _walk(hold=False) == [1.0, 0.5, 0.25, 0.5, 0.25, 0.5, 0.25, 0.25]
    held = _walk(hold=True)
    assert held == [1.0, 0.5, 0.25, 0.25, 0.5, 0.25, 0.25]
    assert sum(d > 0.3 for d in held) < sum(d > 0.3 for d in _walk(hold=False))
