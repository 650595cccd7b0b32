"""``scan`` over several agents, here and as Ray tasks (one per agent × attack)."""

from __future__ import annotations

import json

import pytest

from robustcheck.cli import main


def _without_timings(doc):
    """The document less its wall-clock seconds (the only thing a run may change)."""
    if isinstance(doc, dict):
        return {k: _without_timings(v) for k, v in doc.items() if k != "wall_s"}
    if isinstance(doc, list):
        return [_without_timings(v) for v in doc]
    return doc


def test_several_agents_get_a_table_each_and_one_document(tmp_path, capsys):
    out = tmp_path / "scans.json"
    argv = ["scan", "FetchReach-v4/ddpg", "FetchReach-v4/gcsl", "--episodes", "1",
            "--attack", "scr-pgd(eps=0.1, neg=-s-g)", "--json", str(out)]  # fmt: skip
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "FetchReach-v4/ddpg on" in text and "FetchReach-v4/gcsl on" in text
    docs = json.loads(out.read_text())["scans"]
    assert [d["agent"] for d in docs] == ["FetchReach-v4/ddpg", "FetchReach-v4/gcsl"]
    one = tmp_path / "one.json"
    assert main([*argv[:2], *argv[3:-1], str(one)]) == 0  # one agent: the document itself
    assert _without_timings(json.loads(one.read_text())) == _without_timings(docs[0])


@pytest.mark.slow
def test_scan_on_a_local_ray_cluster_equals_the_serial_run(tmp_path, make_sb3_zips):
    """Every evaluation a Ray task (local Ray, 2 CPUs): a zoo agent with its own normaliser
    and an SB3 agent whose ε statistics come from its rollouts (measured once, before the
    fan-out) give the serial run's numbers, every episode's return included."""
    pytest.importorskip("ray")
    zips = make_sb3_zips(tmp_path, (16, 16), seed=3)
    argv = ["scan", "FetchReach-v4/ddpg", str(zips["td3"][1]), "--env", "FetchReach-v4",
            "--episodes", "2", "--seeds", "0,1"]  # fmt: skip
    assert main([*argv, "--json", str(tmp_path / "serial.json")]) == 0
    assert main([*argv, "--ray", "--json", str(tmp_path / "ray.json")]) == 0
    serial = json.loads((tmp_path / "serial.json").read_text())["scans"]
    fanned = json.loads((tmp_path / "ray.json").read_text())["scans"]
    assert _without_timings(serial) == _without_timings(fanned)
    assert serial[1]["stats_source"].startswith("clean rollouts of the agent")  # its own
    assert len(serial[0]["attacks"]["0.1"]) == 9 and serial[0]["attacks"]["0.1"][0]["returns"]


def test_a_ray_address_with_no_cluster_is_one_clear_error():
    pytest.importorskip("ray")
    from robustcheck.distributed import run_tasks
    from robustcheck.errors import UsageError

    with pytest.raises(UsageError, match=r"--ray notanaddress: no Ray cluster there \(.*\): give"):
        run_tasks(print, [], "notanaddress")
