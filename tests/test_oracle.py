"""The oracle (cassie_mjx.tasks.dodge.oracle): a ball counts as dodgeable when some hop
plan dodges it in the real MJX physics over the shipped π_L."""

import pytest

from cassie_mjx.tasks.dodge import oracle


def test_a_well_timed_hop_dodges_and_a_hop_that_never_comes_does_not():
  # Setup 1 (1.75 m/s straight at Cassie): the scripted π_H's timing
  # (lead 0.1 m, toward 0.5) dodges every ball; lead -3 m never triggers a hop.
  res = oracle.oracle(1, balls=2, seed=5, leads=(0.1, -3.0), toward=(0.5,), progress=False)
  assert res["plans"] == 2 and res["balls"] == 2
  assert [p["lead_m"] for p in res["per_plan"]] == [pytest.approx(0.1), -3.0]
  assert [p["dodge_rate"] for p in res["per_plan"]] == [1.0, 0.0]
  assert res["dodgeable"] == 1.0
  assert all(b["plan"]["lead_m"] == pytest.approx(0.1) for b in res["per_ball"])
  assert res["episode_length"] > max(b["r0_m"] / b["speed_mps"] for b in res["per_ball"]) * 30


@pytest.mark.parametrize("kwargs, message", [
    ({"setup": 4}, "--setup must be 1, 2 or 3, got 4"),
    ({"setup": 1, "balls": 0}, "--balls must be >= 1, got 0"),
    ({"setup": 1, "toward": (1.5,)}, r"toward values are fractions .* got \[1.5\]"),
    ({"setup": 1, "leads": ()}, "lead grid is empty"),
    ({"setup": 1, "policy": "no_such_policy"}, "--policy 'no_such_policy' is neither a folder nor a shipped policy"),
])
def test_bad_oracle_arguments_name_themselves(kwargs, message):
  with pytest.raises((ValueError, FileNotFoundError), match=message):
    oracle.oracle(**kwargs, progress=False)
