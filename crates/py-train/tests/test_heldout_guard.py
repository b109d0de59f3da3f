"""Training refuses the held-out evaluation set and its reserved generator seeds (issue 19)."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import pytest
from train_helpers import tiny

from hmmarl.train import ConfigError, from_dict
from hmmarl.train.heldout import (
    RESERVED_GENERATOR_SEEDS,
    HeldOutError,
    check_generator_seed,
    held_out_reason,
)
from hmmarl.train.trainer import AgentTrainer

ROOT = Path(__file__).resolve().parents[3]
HELDOUT = ROOT / "assets" / "vessels" / "heldout"


def _exp(anatomy: object, eval_anatomies: object = ("patient-01",)) -> dict:
    return {
        "mode": "hm",
        "env": {"anatomy": anatomy},
        "eval": {"anatomies": list(eval_anatomies)},
        "agents": [{"task": "A1"}],
    }


def test_the_reserved_range_is_the_manifest_s() -> None:
    manifest = json.loads((HELDOUT / "manifest.json").read_text())
    lo, hi = manifest["reserved_generator_seeds"]
    assert (RESERVED_GENERATOR_SEEDS.start, RESERVED_GENERATOR_SEEDS.stop - 1) == (lo, hi)
    for m in manifest["members"]:
        if "generator_seed" in m:
            assert m["generator_seed"] in RESERVED_GENERATOR_SEEDS, m


def test_reserved_generator_seeds_are_refused() -> None:
    for seed in (90_000, 90_001, 99_999):
        with pytest.raises(HeldOutError, match=f"generator seed {seed} is reserved"):
            check_generator_seed(seed)
    assert check_generator_seed(89_999) == 89_999
    assert check_generator_seed(100_000) == 100_000


def test_every_shipped_member_is_recognised() -> None:
    files = sorted(HELDOUT.glob("heldout-*.json"))
    assert len(files) == 34
    for f in files:
        assert held_out_reason(f) is not None, f
        assert held_out_reason(f.stem) is not None, f.stem
    for ok in ("patient-01", "phantom", str(ROOT / "assets" / "vessels" / "patient-03.json")):
        assert held_out_reason(ok) is None, ok


def test_experiments_on_held_out_anatomies_are_refused(tmp_path: Path) -> None:
    from_dict(_exp("patient-01"), "ok")
    from_dict(_exp(["patient-01", "patient-02"]), "ok")
    # A member copied under an innocent name keeps its stored name.
    disguised = tmp_path / "patient-11.json"
    shutil.copy(HELDOUT / "heldout-05.json", disguised)
    # Anything put into the set's directory is held out, whatever it is called.
    extra = tmp_path / "assets" / "vessels" / "heldout" / "extra.json"
    extra.parent.mkdir(parents=True)
    shutil.copy(ROOT / "assets" / "vessels" / "patient-01.json", extra)
    bad = {
        "it is the held-out set": _exp("heldout"),
        "heldout-03 is a member": _exp(["patient-01", "heldout-03"]),
        "heldout-01.json is a member": _exp(str(HELDOUT / "heldout-01.json")),
        "in the held-out set's directory": _exp(str(extra)),
        "stored name 'heldout-05'": _exp(str(disguised)),
        "\\[eval\\] anatomies: anatomy 'heldout-patient-02-aug'": _exp(
            "patient-01", ["heldout-patient-02-aug"]
        ),
    }
    for message, data in bad.items():
        with pytest.raises(ConfigError, match=message):
            from_dict(data, "bad")


def test_the_trainer_refuses_an_experiment_built_by_hand(tmp_path: Path) -> None:
    exp = tiny()
    bad = dataclasses.replace(exp, eval=dataclasses.replace(exp.eval, anatomies=("heldout-07",)))
    with pytest.raises(HeldOutError, match="heldout-07"):
        AgentTrainer(bad, bad.agents[0], tmp_path / "run", quiet=True)
