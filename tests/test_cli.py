"""The command line: bad input gets one clear line and exit code 2, nothing written."""

from __future__ import annotations

import json
import pickle
import subprocess
import sys

import numpy as np
import pytest

from robustcheck.cli import main

ZOO = "FetchReach-v4/ddpg"
TRAIN = ["train", "--env", "FetchReach-v4", "--dataset", "d", "--out", "o"]


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize(
    "argv, msg",
    [
        (["scan", ZOO, "--env", "FetchReach-v1"], "unknown env id"),
        (["scan", ZOO, "--env", "FetchPush-v4"], "does not fit FetchPush-v4"),
        (["scan", ZOO, "--eps", "-0.1"], "≥ 0"),
        (["scan", ZOO, "--eps", "nan"], "finite"),
        (["scan", ZOO, "--attack", "fgsm(eps=0.1)"], "unknown attack"),
        (["scan", ZOO, "--attack", "scr-pgd(eps=nan)"], "finite"),
        (["scan", "no/such-agent"], "neither a zoo agent nor a file"),
        (["atacks"], "unknown command 'atacks' (did you mean attacks?)"),
        (["scan", ZOO, "--attack", "uniform(eps=0.2)", "--eps", "0.05,0.1"], "carry eps="),
        (["scan", ZOO, "--attack", "scr-pgd", "--eps", "0.3", "--space", "raw"], "--eps, --space"),
        (["scan", ZOO, "--attack", "scr-pgd", "--target", "goal"], "--target: the paper's"),
        (["resluts", "--seeds", "0"], "did you mean results?"),
        (["scan", ZOO, "--critic-from", ZOO, "--attack", "uniform"], "none of the --attack"),
        (["scan", ZOO, "--critic-from", "FetchPush-v4/ddpg"], "give a critic of an agent of the"),
        (["scan", ZOO, "--critic-from", "no/such-agent"], "neither a zoo agent nor a file"),
        (["collect", "--env", "FetchFly-v4", "--out", "x"], "unknown env id"),
        (
            [*TRAIN, "--threads", "-1"],
            "argument --threads: -1 must be ≥ 0",
        ),
        (
            [*TRAIN, "--simsr-weight", "0.1"],
            "applies to SimSR algorithms",
        ),
        (
            [*TRAIN, "--algo", "gcsl-simsr", "--simsr-weight", "0"],
            "must be > 0",
        ),
        ([*TRAIN, "--simsr-scale", "0.02"], "--simsr-scale applies to SimSR"),
        ([*TRAIN, "--simsr-joint"], "--simsr-joint applies to SimSR"),
    ],
)
def test_bad_input_exits_2_with_one_clear_line(capsys, tmp_path, argv, msg):
    code, _, err = run(capsys, *argv)
    assert code == 2
    assert msg in err
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_bad_checkpoints_exit_2(capsys, tmp_path):
    from robustcheck.zoo import Zoo

    good = Zoo.discover().resolve(ZOO)[0].read_bytes()
    truncated = tmp_path / "truncated.safetensors"
    truncated.write_bytes(good[:1000])
    tampered = tmp_path / "tampered.safetensors"
    tampered.write_bytes(good[:-4] + bytes(b ^ 0xFF for b in good[-4:]))
    pkl = tmp_path / "agent.safetensors"
    pkl.write_bytes(pickle.dumps({"weights": [1, 2, 3]}))
    report = tmp_path / "report.json"
    report.write_text('{"version": 1, "evaluations": []}')
    png = tmp_path / "scan.png"
    png.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(64))
    for path, msg in ((truncated, "truncated"), (tampered, "integrity"), (pkl, "pickle"),
                      (report, "is JSON, not a"), (png, "is a PNG image, not a")):  # fmt: skip
        code, _, err = run(capsys, "scan", str(path), "--episodes", "1")
        assert code == 2 and msg in err and "Traceback" not in err


@pytest.mark.parametrize(
    "argv",
    [
        ["scan", ZOO],
        ["fix", ZOO, "--attack", "sa-pgd(eps=0.1)", "--min-return", "25", "--out", "h.safetensors"],
    ],
)
def test_a_plot_without_matplotlib_is_refused_before_any_work(capsys, tmp_path, monkeypatch, argv):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # (import fails, as uninstalled)
    code, out, err = run(capsys, *argv, "--plot", "p.png")
    assert code == 2 and "matplotlib" in err and len(err.strip().splitlines()) == 1, err
    assert "evaluating" not in out + err and list(tmp_path.iterdir()) == []


def test_scan_writes_json_and_plot(capsys, tmp_path):
    js, png = tmp_path / "scan.json", tmp_path / "scan.png"
    code, out, err = run(
        capsys,
        "scan",
        ZOO,
        "--episodes",
        "2",
        "--attack",
        "uniform(eps=0.1)",
        "--attack",
        "scr-pgd(eps=0.1, neg=-s-g)",
        "--json",
        str(js),
        "--plot",
        str(png),
    )
    assert code == 0, err
    doc = json.loads(js.read_text())
    assert doc["agent"] == ZOO and doc["space"] == "norm"
    assert len(doc["attacks"]["0.1"]) == 2
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert "Nature" in out
    words = " ".join(out.split())  # (the title wraps): the specs' own ε, not --eps's
    assert "each attack's own ε, target and space" in words and "as given" in out
    assert "SA attacks used" not in out + err  # no SA attack ran: no critic to name
    assert "1 seed(s) × 2 episodes (± over the episodes)" in words  # (over seeds' means
    # with several: Result.std)


def test_scan_through_another_critic_takes_an_ensemble_with_sa_members(capsys):
    """worst(...) holds SA attacks: --critic-from applies to them, and the table says so."""
    code, out, err = run(capsys, "scan", ZOO + "+sareg", "--critic-from", ZOO, "--episodes", "1",
                         "--attack", "worst(eps=0.1)")  # fmt: skip
    assert code == 0, err
    assert "worst(eps=0.1" in out  # (its column: the worst member, whichever it was)
    import robustcheck as rc

    via = rc.with_critic(rc.load_agent(ZOO + "+sareg"), rc.load_agent(ZOO))
    members = rc.evaluate(via, "FetchReach-v4", "worst(eps=0.1)", episodes=1).members
    assert {m.critic for m in members if m.attack.startswith("sa-")} == {
        f"critic of {ZOO} (ddpg critic), transferred"
    }


def test_scan_refuses_unwritable_json_before_evaluating(capsys, tmp_path):
    code, _, err = run(capsys, "scan", ZOO, "--json", str(tmp_path / "no" / "dir" / "x.json"))
    assert code == 2 and "does not exist" in err


def test_console_script_runs():
    proc = subprocess.run(
        [sys.executable, "-m", "robustcheck.cli", "zoo", "list"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0 and ZOO in proc.stdout


def test_train_refuses_to_overwrite(capsys, tmp_path):
    out = tmp_path / "agent.safetensors"
    out.write_bytes(b"precious")
    code, _, err = run(
        capsys, "train", "--env", "FetchReach-v4", "--dataset", str(tmp_path), "--out", str(out)
    )
    assert code == 2 and "already exists" in err
    assert out.read_bytes() == b"precious"


def test_train_on_a_non_dataset_is_refused(capsys, tmp_path):
    code, _, err = run(
        capsys,
        "train",
        "--env",
        "FetchReach-v4",
        "--dataset",
        str(tmp_path),
        "--out",
        str(tmp_path / "a.safetensors"),
    )
    assert code == 2 and "not a Minari dataset" in err


@pytest.mark.slow
def test_reproduce_runs_the_protocol_over_seeds(capsys, tmp_path):
    out = tmp_path / "rep"
    code, _, err = run(
        capsys,
        "reproduce",
        "--env",
        "FetchReach-v4",
        "--algo",
        "gcsl",
        "--seeds",
        "0,1",
        "--out-dir",
        str(out),
        "--episodes",
        "2",
        "--data-episodes",
        "40",
        "--epochs",
        "1",
        "--cycles",
        "2",
        "--batches",
        "5",
        "--eval-critic-updates",
        "10",
        "--lr-actor",
        "0.002",
        "--threads",
        "1",
    )
    assert code == 0, err
    doc = json.loads((out / "reproduce.json").read_text())
    assert set(doc["per_seed"]) == {"0", "1"}
    nature = [v["Nature"] for v in doc["per_seed"].values()]
    assert doc["summary"]["Nature"]["mean"] == pytest.approx(sum(nature) / 2)
    assert "SCR-PGD -s-g" in doc["summary"]
    assert doc["paper"]["Nature"] == 22.04  # the paper's row beside ours (Table 1)
    assert "paper" in err and "22.04" in err
    # each seed records the commands that made it (what `zoo add` names), and the
    # recorded collect command makes the very dataset the seeds trained on
    from robustcheck.checkpoint import load_agent_file
    from robustcheck.data.dataset import load_dataset

    _, meta = load_agent_file(out / "gcsl-seed1.safetensors")
    assert meta["train"]["lr_actor"] == 0.002  # train's optimiser options, shared
    assert meta["command"].startswith("robustcheck reproduce --env FetchReach-v4 --algo gcsl")
    assert meta["command"].endswith("(this agent: gcsl-seed1.safetensors there)")
    collect_cmd = meta["dataset"]["recipe"]["command"].split()
    assert collect_cmd[:2] == ["robustcheck", "collect"]
    again = tmp_path / "again"
    assert main([*collect_cmd[1:-1], str(again)]) == 0
    a = load_dataset(meta["dataset"]["path"], "FetchReach-v4")
    b = load_dataset(again, "FetchReach-v4")
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    # the same out-dir with another recipe: refused before any work, nothing replaced
    before = (out / "gcsl-seed0.safetensors").read_bytes()
    argv = ["reproduce", "--env", "FetchReach-v4", "--algo", "gcsl", "--seeds", "0,1",
            "--out-dir", str(out), "--data-episodes", "40", "--epochs", "2"]  # fmt: skip
    code, _, err = run(capsys, *argv)
    assert code == 2 and "was trained with other settings (" in err and "epochs 1 → 2" in err
    assert (out / "gcsl-seed0.safetensors").read_bytes() == before


def test_no_arguments_scans_the_embedded_default(capsys):
    code, out, err = run(capsys)
    assert code == 0, err
    assert "FetchReach-v4/ddpg" in out and "SCR-PGD -s-g" in out and "normalised" in out


def test_progress_in_a_log_file_is_plain_lines():
    """Background jobs log to files: one line per interval and one at the end, no bar."""
    import io

    from rich.console import Console

    from robustcheck.cli.common import LogProgress

    buf = io.StringIO()
    now = [0.0]
    bar = LogProgress(Console(file=buf, width=200), every=30)
    bar.clock = lambda: now[0]
    with bar:
        task = bar.add_task("collect FetchPush-v4", total=100, info="")
        for _ in range(10):
            now[0] += 10
            bar.advance(task, 5)  # a line every 30 s: at 30, 60 and 90 s
        bar.update(task, completed=100, info="done")  # and at the end
    lines = buf.getvalue().splitlines()
    assert lines == [
        "collect FetchPush-v4: 15/100 [0:30]",
        "collect FetchPush-v4: 30/100 [1:00]",
        "collect FetchPush-v4: 45/100 [1:30]",
        "collect FetchPush-v4: 100/100 [1:40] done",
    ]
    buf.truncate(0), buf.seek(0)
    with bar:  # a total that changes on the way (fix: fine-tuning, then from scratch)
        task = bar.add_task("fix", total=20, info="")
        bar.update(task, completed=20, total=100)
        now[0] += 30
        bar.update(task, completed=50, total=100)
    assert buf.getvalue().splitlines() == ["fix: 50/100 [0:30]"]


def test_recorded_command_is_the_from_scratch_recipe():
    # a resumed run equals an uninterrupted one, so --resume/--overwrite are not recipe
    from robustcheck.cli.common import command_line

    argv = ["train", "--env", "FetchPush-v4", "--resume", "--out", "a b", "--overwrite"]
    assert command_line(argv) == "robustcheck train --env FetchPush-v4 --out 'a b'"


def test_every_option_of_every_command_has_help():
    import argparse

    from robustcheck.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    missing = [
        f"{name} {'/'.join(a.option_strings) or a.dest}"
        for name, sp in sub.choices.items()
        for a in sp._actions
        if not a.help
    ]
    assert not missing, missing


def test_a_closed_pipe_ends_quietly():
    """`robustcheck zoo show NAME | head -1`: the reader leaves early; no traceback."""
    import os

    read, write = os.pipe()
    os.close(read)  # the reader is gone before anything is written
    proc = subprocess.run(
        [sys.executable, "-m", "robustcheck.cli", "zoo", "show", "FetchReach-v4/ddpg"],
        stdout=write,
        stderr=subprocess.PIPE,
        text=True,
        timeout=120,
    )
    os.close(write)
    assert proc.returncode == 141 and "Traceback" not in proc.stderr, proc.stderr


def test_help_and_version_import_neither_torch_nor_mujoco():
    """`robustcheck --help` builds only the one-line entries: no heavy import."""
    code = (
        "import sys\n"
        "from robustcheck.cli import main\n"
        "for argv in (['--help'], ['--version']):\n"
        "    assert main(argv) == 0\n"
        "heavy = sorted(m for m in ('torch', 'mujoco', 'gymnasium') if m in sys.modules)\n"
        "print('heavy:', heavy)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "heavy: []" in proc.stdout
    assert "robustcheck " + __import__("robustcheck").__version__ in proc.stdout
    for name in ("scan", "attacks", "fix", "zoo"):
        assert name in proc.stdout  # every command listed


def test_python_dash_m_runs_the_command():
    proc = subprocess.run(
        [sys.executable, "-m", "robustcheck", "--version"], capture_output=True, text=True
    )
    assert proc.returncode == 0 and proc.stdout.startswith("robustcheck ")


def test_attacks_lists_every_kind_from_the_spec_registry(capsys):
    from robustcheck.attacks import KINDS, parse

    code, out, _ = run(capsys, "attacks", "--json")
    doc = json.loads(out)
    assert code == 0 and [k["kind"] for k in doc] == list(KINDS)
    scr = next(k for k in doc if k["kind"] == "scr-pgd")
    keys = {k["name"]: k for k in scr["keys"]}
    assert keys["steps"]["default"] == 10 and keys["neg"]["default"] == "-s-g"
    assert "Negative tuple" in keys["neg"]["doc"] and not scr["needs_critic"]
    assert all(parse(k["example"]) == parse(k["example"]).__class__() for k in doc)
    aliases = {a: k["kind"] for k in doc for a in k["aliases"]}
    assert aliases == {"clean": "none", "nature": "none", "worst-of": "worst"}
    assert all(type(parse(a)) is KINDS[kind] for a, kind in aliases.items())
    code, out, _ = run(capsys, "attacks")
    assert code == 0 and "scr-pgd" in out and "needs a critic" in out
    assert "``" not in out  # docstrings' code marks dropped for the terminal


def test_output_paths_are_checked_before_any_work(capsys, tmp_path):
    code, _, err = run(capsys, "scan", "--json", str(tmp_path))
    assert code == 2 and "is a directory" in err
    code, _, err = run(capsys, "scan", "--plot", str(tmp_path / "missing" / "x.png"))
    assert code == 2 and "does not exist" in err


def test_reproduce_data_recipes_other_than_the_papers_and_a_mismatched_dataset(tmp_path):
    from robustcheck.data.dataset import dataset_info
    from robustcheck.errors import UsageError
    from robustcheck.reproduce import Protocol, shared_dataset

    p = Protocol("FetchReach-v4", "gcsl", data_episodes=4, expert_share=0.5)
    path, data = shared_dataset(p, tmp_path)
    assert path.name == "data-FetchReach-v4-e0.5-s0" and len(data.obs) == 4
    assert dataset_info(path)["robustcheck_recipe"]["expert_fraction"] == 0.5
    assert Protocol("FetchReach-v4", "gcsl").expert_fraction == 0.0  # the paper's
    assert Protocol("FetchPush-v4", "gcsl").expert_fraction == 0.1
    assert Protocol("PointMaze_UMaze-v3", "gcsl").expert_fraction == 0.0  # no expert there
    with pytest.raises(UsageError, match="holds another dataset"):
        shared_dataset(Protocol("FetchReach-v4", "gcsl", data_episodes=5, expert_share=0.5),
                       tmp_path)  # fmt: skip
    with pytest.raises(UsageError, match="--expert-fraction"):
        Protocol("FetchPush-v4", "gofar", expert_share=1.5)
    # the paper's 10 % of 5 episodes is no expert episode; an env without an expert has none
    with pytest.raises(UsageError, match="give --data-episodes 10 or more, or --expert-fraction 0"):
        Protocol("FetchPush-v4", "gofar", data_episodes=5)
    with pytest.raises(UsageError, match="no scripted expert for PointMaze_UMaze-v3"):
        Protocol("PointMaze_UMaze-v3", "gcsl", expert_share=0.5)


def test_simsr_trains_with_the_bounded_scale_unless_told_the_literal_one(tmp_path, reach_episodes):
    """New SimSR trainings default to the bounded target (scale 1 − γ, recorded in the
    checkpoint); ``--simsr-scale 1`` is Thm. 1 as written and, like every training from
    before that default, records no scale; a recorded config without one means 1."""
    from robustcheck.agent import GCAgent
    from robustcheck.algos import TrainConfig
    from robustcheck.algos.gcsl import GCSL
    from robustcheck.algos.simsr import WithSimSR, bounded_scale
    from robustcheck.checkpoint import load_tensors
    from robustcheck.data.dataset import save_dataset

    data = save_dataset(tmp_path / "d", reach_episodes, "FetchReach-v4", recipe={"policy": "r"})
    tiny = ["--epochs", "1", "--cycles", "1", "--batches", "2", "--batch-size", "32",
            "--eval-episodes", "1"]  # fmt: skip
    for extra, want in (([], bounded_scale(TrainConfig.gamma)), (["--simsr-scale", "1"], None)):
        out = tmp_path / f"a{len(extra)}.safetensors"
        argv = ["train", "--env", "FetchReach-v4", "--algo", "ddpg-simsr", "--dataset",
                str(data), "--out", str(out), *tiny, *extra]  # fmt: skip
        assert main(argv) == 0
        assert load_tensors(out)[1]["train"]["extra"].get("simsr_scale") == want
    assert bounded_scale(0.98) == pytest.approx(0.02)
    agent = GCAgent(10, 3, 4)
    assert WithSimSR(GCSL(agent, TrainConfig()), agent, TrainConfig()).scale == 1.0


def test_a_scan_of_an_agent_that_never_succeeds_says_so(capsys, tmp_path):
    import torch

    from robustcheck.agent import GCAgent
    from robustcheck.checkpoint import save_agent

    torch.manual_seed(0)
    path = tmp_path / "untrained.safetensors"
    save_agent(path, GCAgent(10, 3, 4), {"env_id": "FetchReach-v4", "algo": "ddpg"})
    code, _, err = run(capsys, "scan", str(path), "--episodes", "2", "--attack", "uniform")
    assert code == 0, err
    assert "No clean episode succeeded" in " ".join(err.split())
    code, _, err = run(capsys, "scan", ZOO, "--episodes", "2", "--attack", "uniform")
    assert "No clean episode succeeded" not in err  # the zoo agent does


def test_a_worst_column_names_the_member_that_won(capsys):
    code, out, err = run(capsys, "scan", ZOO, "--attack", "worst(eps=0.1)", "--episodes", "1")
    assert code == 0, err
    assert "(SCR-FGSM <s,−g>)" in out  # the zoo agent's worst attack, from its scan table
