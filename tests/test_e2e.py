"""End to end on the real FetchReach env with small budgets: collect → train → scan."""

from __future__ import annotations

import json

import pytest

from robustcheck.checkpoint import load_agent_file
from robustcheck.cli import main


@pytest.mark.slow
def test_collect_train_scan_on_real_fetch_reach(tmp_path, capsys):
    data, ckpt, report = tmp_path / "data", tmp_path / "ddpg.safetensors", tmp_path / "scan.json"
    assert (
        main(
            [
                "collect",
                "--env",
                "FetchReach-v4",
                "--episodes",
                "500",
                "--seed",
                "0",
                "--out",
                str(data),
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "train",
                "--env",
                "FetchReach-v4",
                "--algo",
                "ddpg",
                "--dataset",
                str(data),
                "--out",
                str(ckpt),
                "--epochs",
                "3",
                "--cycles",
                "20",
                "--batches",
                "20",
                "--threads",
                "1",
                "--plot",
                str(tmp_path / "curve.png"),
            ]
        )
        == 0
    )
    assert (tmp_path / "curve.png").read_bytes()[:4] == b"\x89PNG"
    _, meta = load_agent_file(ckpt)
    assert meta["algo"] == "ddpg" and meta["dataset"]["recipe"]["episodes"] == 500
    assert meta["command"].startswith("robustcheck train")
    assert (
        main(
            [
                "scan",
                str(ckpt),
                "--episodes",
                "10",
                "--attack",
                "uniform(eps=0.1)",
                "--attack",
                "scr-pgd(eps=0.1, target=state, neg=-s-g)",
                "--json",
                str(report),
            ]
        )
        == 0
    )
    doc = json.loads(report.read_text())
    assert doc["clean"]["success_rate"] >= 0.9, doc["clean"]["success_rate"]
    scr = doc["attacks"]["0.1"][1]
    assert scr["attack"] == "scr-pgd(eps=0.1, target=state, neg=-s-g)"
    assert len(scr["returns"][0]) == 10
