"""hmmarl.evaluate runs nav-env's evaluation: the report equals `hmmarl eval --json`'s."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from env_helpers import hmmarl_cli

import hmmarl

FIXTURES = Path(__file__).resolve().parents[4] / "shared" / "fixtures" / "imitation-probe" / "hm-1"


def test_expert_report_equals_the_cli() -> None:
    args = [
        "--task",
        "A2L",
        "--task",
        "A3R",
        "--anatomy",
        "patient-02",
        "--episodes",
        "2",
        "--seed",
        "5",
    ]
    cli = json.loads(hmmarl_cli("eval", "--agents", "expert", *args, "--json"))
    py = hmmarl.evaluate(
        "expert", tasks=["A2L", "A3R"], anatomies=["patient-02"], episodes=2, seed=5
    )
    assert py == cli
    assert hmmarl.success_rates(py) == {"A2L": 100.0, "A3R": 100.0}


@pytest.mark.skipif(not FIXTURES.is_dir(), reason="the imitation-probe fixtures are not here")
def test_agents_report_equals_the_cli_with_options() -> None:
    cli = json.loads(
        hmmarl_cli(
            "eval", "--agents", str(FIXTURES), "--task", "A12L", "--episodes", "1",
            "--seed", "2", "--max-steps", "400", "--compliant-walls", "--json",
        )
    )  # fmt: skip
    py = hmmarl.evaluate(
        str(FIXTURES), tasks=["A12L"], episodes=1, seed=2, max_steps=400, compliant_walls=True
    )
    assert py == cli and py["walls"] == "compliant"


def test_bad_settings_raise_named_errors(tmp_path: Path) -> None:
    with pytest.raises(hmmarl.EnvConfigError, match="neither `expert` nor a directory"):
        hmmarl.evaluate(tmp_path / "missing", tasks=["A1"], episodes=1)
    with pytest.raises(hmmarl.PolicyLoadError, match="A1.safetensors"):
        hmmarl.evaluate(tmp_path, tasks=["A1"], episodes=1)
    with pytest.raises(hmmarl.EnvConfigError, match="unknown task"):
        hmmarl.evaluate(tasks=["A9"], episodes=1)
    with pytest.raises(hmmarl.EnvConfigError, match="mode"):
        hmmarl.evaluate(mode="xx", tasks=["A1"], episodes=1)
    with pytest.raises(hmmarl.EnvConfigError, match="episodes"):
        hmmarl.evaluate(tasks=["A1"], episodes=0)
    with pytest.raises(hmmarl.AnatomyError):
        hmmarl.evaluate(tasks=["A1"], anatomies=["patient-99"], episodes=1)
