"""``robustcheck fix``: a failing SCR-PGD assertion → fix → the same assertion passes, on
the real zoo agent and real FetchReach; the --from-report path from a real pytest run;
faults (kill, --out = input, impossible thresholds, bad reports)."""

from __future__ import annotations

import dataclasses
import json
import os
import pickle
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

import robustcheck as rc
from robustcheck.checkpoint import file_sha256, load_agent_file, load_tensors, save_agent
from robustcheck.cli import main
from robustcheck.data.dataset import save_dataset
from robustcheck.errors import UsageError
from robustcheck.fix import Requirement, best_attempt_path, check_requirements, work_dir
from robustcheck.zoo import Zoo

ZOO = "FetchReach-v4/ddpg"
SCR = "scr-pgd(eps=0.1, target=state, neg=s-g)"
MIN_RETURN = 20.0
SMALL = ["--cycles", "5", "--batches", "20", "--batch-size", "256", "--workers", "1"]


def resolve(ref):
    """A zoo name's checkpoint file (and display name), on the default search path."""
    return Zoo.discover().resolve(ref)


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def small_reach_data(tmp_path_factory, reach_episodes):
    """40 real random-policy FetchReach episodes as a Minari dataset."""
    path = tmp_path_factory.mktemp("data") / "reach-40"
    save_dataset(path, reach_episodes, "FetchReach-v4", recipe={"env_id": "FetchReach-v4"})
    return str(path)


@pytest.mark.slow
def test_failing_scr_assertion_is_fixed_and_then_passes(capsys, tmp_path, small_reach_data):
    before = rc.evaluate(ZOO, "FetchReach-v4", SCR, episodes=10, seeds=[0])
    with pytest.raises(AssertionError):
        rc.assert_robust(before, min_return=MIN_RETURN)
    src = resolve(ZOO)[0]
    sha = file_sha256(src)
    out = tmp_path / "hardened.safetensors"
    code, stdout, err = run(
        capsys, "fix", ZOO, "--attack", SCR, "--min-return", str(MIN_RETURN),
        "--dataset", small_reach_data, "--budget", "3", *SMALL, "--out", str(out),
        "--json", str(tmp_path / "fix.json"), "--plot", str(tmp_path / "fix.png"),
    )  # fmt: skip
    assert code == 0, err
    assert "fixed" in stdout and "after" in stdout  # the before/after table: the result
    assert (tmp_path / "fix.png").read_bytes()[:4] == b"\x89PNG"
    assert file_sha256(src) == sha  # the input is only read
    assert not work_dir(out).exists()
    hardened = rc.load_agent(str(out))
    after = rc.evaluate(hardened, "FetchReach-v4", SCR, episodes=10, seeds=[0])
    rc.assert_robust(after, min_return=MIN_RETURN)  # the same assertion now passes
    clean_before = rc.evaluate(ZOO, "FetchReach-v4", None, episodes=10, seeds=[0]).mean
    clean_after = rc.evaluate(hardened, "FetchReach-v4", None, episodes=10, seeds=[0]).mean
    assert clean_after >= 0.95 * clean_before
    meta = load_tensors(out)[1]
    assert meta["parent"]["sha256"] == sha and meta["algo"] == "ddpg+scaa"
    assert meta["fix"]["status"] == "fixed" and meta["fix"]["defense"] == "scaa"
    assert meta["fix"]["after"][1]["mean"] == pytest.approx(after.mean)
    doc = json.loads((tmp_path / "fix.json").read_text())
    assert doc["status"] == "fixed" and doc["exit_code"] == 0
    assert "before" in stdout and "after" in stdout  # the table is the result: stdout


def test_already_robust_agent_writes_nothing(capsys, tmp_path):
    out = tmp_path / "x.safetensors"
    code, _, err = run(
        capsys, "fix", ZOO, "--attack", "uniform(eps=0.01)", "--min-return", "20",
        "--episodes", "2", "--out", str(out),
    )  # fmt: skip
    assert code == 0 and "already meets every requirement" in err
    assert not out.exists() and not work_dir(out).exists()


@pytest.mark.parametrize(
    "extra, msg",
    [
        (["--min-return", "40"], "can never be met"),
        (["--min-return", "-1"], "≥ 0"),
        (["--min-return", "20", "--attack", "none"], "clean evaluation"),
        (["--min-return", "20", "--budget", "0"], "--budget"),
        (["--min-return", "20", "--lr", "0"], "--lr"),
        (["--min-return", "20", "--env", "FetchPush-v4"], "trained on FetchReach-v4"),
        (["--min-return", "20", "--dataset", "/no/such/data"], "does not exist"),
    ],
)
def test_bad_input_is_refused_before_any_training(capsys, tmp_path, extra, msg):
    out = tmp_path / "x.safetensors"
    argv = ["fix", ZOO, "--out", str(out), "--episodes", "1"]
    if "--attack" not in extra:
        argv += ["--attack", SCR]
    code, _, err = run(capsys, *argv, *extra)
    assert code == 2 and msg in err and "Traceback" not in err
    assert not out.exists() and not work_dir(out).exists()


def test_out_equal_to_the_input_is_refused(capsys):
    src = resolve(ZOO)[0]
    sha = file_sha256(src)
    for out in (str(src), os.path.relpath(src)):
        code, _, err = run(capsys, "fix", ZOO, "--attack", SCR, "--min-return", "20",
                           "--out", out)  # fmt: skip
        assert code == 2 and "never overwrites its input" in err
    assert file_sha256(src) == sha


def test_worst_of_expands_to_one_requirement_per_member():
    reqs = check_requirements([Requirement("worst(eps=0.1)", 20.0)], has_critic=False)
    assert len(reqs) == 7 and all(r.min_return == 20.0 for r in reqs)  # no SA without a critic
    assert str(reqs[-1].attack) == "scr-pgd(eps=0.1, target=state, neg=-s-g)"
    assert len(check_requirements([Requirement("worst(eps=0.1)", 20.0)])) == 9


def test_impossible_threshold_is_a_usage_error():
    with pytest.raises(UsageError, match="can never be met"):
        check_requirements([Requirement(SCR, 32.0)])


def _agent_with_missing_dataset(tmp_path: Path) -> Path:
    """The zoo agent, re-saved with a dataset that is gone and a small recipe to rebuild it."""
    agent, meta = load_agent_file(resolve(ZOO)[0])
    command = "robustcheck collect --env FetchReach-v4 --episodes 30 --seed 5"
    recipe = {"env_id": "FetchReach-v4", "episodes": 30, "expert_fraction": 0.0, "seed": 5,
              "command": command}  # fmt: skip
    meta = {k: v for k, v in meta.items() if k not in ("path", "sha256")}
    meta["dataset"] = {"path": str(tmp_path / "gone"), "recipe": recipe}
    path = tmp_path / "parent.safetensors"
    save_agent(path, agent, meta)
    return path


@pytest.mark.slow
def test_kill_leaves_input_intact_and_no_out_then_resume_finishes(tmp_path):
    parent = _agent_with_missing_dataset(tmp_path)
    sha = file_sha256(parent)
    out = tmp_path / "hard.safetensors"
    # 31.0 is attainable in principle (< 31.8) but not by this agent in 3 tiny epochs
    argv = [sys.executable, "-m", "robustcheck.cli", "fix", str(parent), "--attack", SCR,
            "--min-return", "31", "--budget", "3", "--cycles", "2", "--batches", "5",
            "--batch-size", "128", "--episodes", "2", "--workers", "1",
            "--out", str(out)]  # fmt: skip
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    state = work_dir(out) / "agent.safetensors.state"
    deadline = time.time() + 240
    while not state.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()[1].decode()[-2000:]
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert file_sha256(parent) == sha
    assert not out.exists() and not best_attempt_path(out).exists()
    # regenerated from the recipe into robustcheck's cache, never where the file says
    assert not (tmp_path / "gone").exists()
    assert list((Path(os.environ["ROBUSTCHECK_CACHE"]) / "datasets").glob("FetchReach-v4-*"))
    # a fresh start is refused while the unfinished fix is there
    again = subprocess.run(argv, capture_output=True, text=True, timeout=120)
    assert again.returncode == 2 and "--resume" in again.stderr
    done = subprocess.run([*argv, "--resume"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 1, done.stderr[-2000:]  # ran out of budget: not fixed
    assert "not fixed" in done.stderr
    assert not out.exists() and best_attempt_path(out).exists()
    meta = load_tensors(best_attempt_path(out))[1]
    assert meta["fix"]["status"] == "not fixed" and meta["epochs_done"] == 3
    assert meta["fix"]["from_scratch"].startswith("robustcheck train ")  # kept for --resume
    assert file_sha256(parent) == sha and not work_dir(out).exists()


TEST_FILE = f"""
def test_reach_resists_scr(robustness):
    robustness.assert_robust("{ZOO}", "FetchReach-v4", "{SCR}", min_return={MIN_RETURN})


def test_reach_resists_noise(robustness):
    robustness.assert_robust("{ZOO}", "FetchReach-v4", "uniform(eps=0.05)", min_return=10)
"""


@pytest.mark.slow
def test_fix_from_a_real_pytest_report(capsys, tmp_path, small_reach_data):
    (tmp_path / "test_agent.py").write_text(TEST_FILE)
    report = tmp_path / "report.json"
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:xdist",
         str(tmp_path / "test_agent.py"), f"--robustcheck-report={report}",
         "--robustcheck-episodes=10"],
        capture_output=True, text=True, timeout=300, cwd=tmp_path,
    )  # fmt: skip
    assert proc.returncode == 1 and "1 failed, 1 passed" in proc.stdout, proc.stdout[-3000:]
    out_dir = tmp_path / "hardened"
    code, _, err = run(
        capsys, "fix", "--from-report", str(report), "--dataset", small_reach_data,
        "--budget", "3", *SMALL, "--out-dir", str(out_dir), "--json", str(tmp_path / "f.json"),
    )  # fmt: skip
    assert code == 0, err
    doc = json.loads((tmp_path / "f.json").read_text())
    assert len(doc["fixes"]) == 1  # only the failing test's agent and attack
    fix = doc["fixes"][0]
    assert [c["attack"] for c in fix["before"][1:]] == [SCR]
    assert fix["before"][1]["mean"] < MIN_RETURN <= fix["after"][1]["mean"]
    hardened = rc.load_agent(fix["out"])
    assert Path(fix["out"]).parent == out_dir
    assert Path(fix["out"]).with_suffix(".png").exists()  # the per-epoch curve
    # the exact evaluation of the report, re-run on the hardened agent, passes
    rc.assert_robust(rc.evaluate(hardened, "FetchReach-v4", SCR, episodes=10, seeds=[0]),
                     min_return=MIN_RETURN)  # fmt: skip


GOOD = {"agent": "a", "env_id": "FetchReach-v4", "attack": SCR, "seeds": [0], "episodes": 2,
        "min_return": 20.0, "passed": False}  # fmt: skip
BAD = ({"seeds": 0}, {"seeds": [0, True]}, {"seeds": []}, {"episodes": "ten"}, {"episodes": 0},
       {"min_return": "x"}, {"passed": "no"}, {"attack": None}, {"agent_path": 5},
       {"vecnormalize": "x.pkl"}, {"env_kwargs": [1]})  # fmt: skip


def _report(*recs: dict) -> bytes:
    return json.dumps({"version": 1, "evaluations": list(recs)}).encode()


@pytest.mark.parametrize(
    "content, msg",
    [
        (b"not json", "not a robustcheck report"),
        (pickle.dumps({"version": 1}), "not a robustcheck report"),
        (json.dumps({"version": 2, "evaluations": []}).encode(), "expected"),
        (json.dumps({"version": 1, "evaluations": [{"agent": "x"}]}).encode(), "lacks"),
        # (hand-edited or foreign records: one line, not a traceback from inside the fixer)
        *[(_report(GOOD | bad), f"evaluation #0 has a bad {next(iter(bad))}") for bad in BAD],
    ],
)
def test_bad_reports_are_refused(capsys, tmp_path, content, msg):
    report = tmp_path / "r.json"
    report.write_bytes(content)
    code, _, err = run(capsys, "fix", "--from-report", str(report))
    assert code == 2 and msg in err and "Traceback" not in err


def test_report_without_failures_fixes_nothing(capsys, tmp_path):
    report = tmp_path / "r.json"
    report.write_text(json.dumps({"version": 1, "evaluations": []}))
    code, _, err = run(capsys, "fix", "--from-report", str(report))
    assert code == 0 and "nothing to fix" in err


def test_report_of_an_agent_that_changed_since_is_refused(capsys, tmp_path):
    agent = tmp_path / "a.safetensors"
    agent.write_bytes(resolve(ZOO)[0].read_bytes())
    rec = {"agent": "a", "agent_path": str(agent), "agent_sha256": "0" * 64,
           "env_id": "FetchReach-v4", "attack": SCR, "seeds": [0], "episodes": 2,
           "min_return": 20.0, "passed": False}  # fmt: skip
    report = tmp_path / "r.json"
    report.write_text(json.dumps({"version": 1, "evaluations": [rec]}))
    out_dir = tmp_path / "hardened"
    code, out, err = run(capsys, "fix", "--from-report", str(report), "--out-dir", str(out_dir))
    assert code == 1 and "has changed since the report" in out + err
    assert "cannot fix a" in out + err and not out_dir.exists()


@pytest.mark.parametrize(
    "rec, message",
    [
        ({"agent": "Sequential", "agent_path": None}, "was an agent object in memory"),
        ({"agent": "gone", "agent_path": "/no/such/a.safetensors"}, "no longer exists"),
    ],
)
def test_report_agents_that_cannot_be_loaded_are_named(capsys, tmp_path, rec, message):
    rec |= {"env_id": "FetchReach-v4", "attack": SCR, "seeds": [0], "episodes": 2,
            "min_return": 20.0, "passed": False}  # fmt: skip
    report = tmp_path / "r.json"
    report.write_text(json.dumps({"version": 1, "evaluations": [rec]}))
    out_dir = tmp_path / "hardened"
    code, out, err = run(capsys, "fix", "--from-report", str(report), "--out-dir", str(out_dir))
    assert code == 1 and message in out + err and "neither a zoo agent" not in out + err
    assert not out_dir.exists()


def test_a_best_attempt_must_beat_the_input():
    from robustcheck.fix import Check, improved

    reqs = [Requirement(SCR, 20.0)]
    before = [Check("none", None, 30.0, 0, 1), Check(SCR, 20.0, 10.0, 0, 0.5)]
    better = [Check("none", None, 29.0, 0, 1), Check(SCR, 20.0, 15.0, 0, 0.7)]
    worse = [Check("none", None, 18.0, 0, 1), Check(SCR, 20.0, 14.0, 0, 0.7)]  # clean fell
    assert improved(before, better, reqs, clean_floor=28.5)
    assert not improved(before, worse, reqs, clean_floor=28.5)  # margin 18 − 28.5 < 10 − 20
    assert not improved(before, before, reqs, clean_floor=28.5)


def test_why_nothing_was_written_names_the_failing_margin():
    """Push DDPG+SCAA (session 6) rose under 7 of 9 attacks and was not kept: the message
    must say it was the clean return, not leave "no epoch beat the input" unexplained."""
    from robustcheck.fix import Check, why_not_improved

    reqs = [Requirement(SCR, 20.0)]
    before = [Check("none", None, 30.0, 0, 1), Check(SCR, 20.0, 10.0, 0, 0.5)]
    clean_fell = [Check("none", None, 18.0, 0, 1), Check(SCR, 20.0, 14.0, 0, 0.7)]
    attack_fell = [Check("none", None, 29.0, 0, 1), Check(SCR, 20.0, 9.0, 0, 0.4)]
    assert why_not_improved(before, clean_fell, reqs, 28.5) == (
        "its clean return 18.00 fell below the floor 28.50"
    )
    assert "-11.00, is not above the input's -10.00" in why_not_improved(
        before, attack_fell, reqs, 28.5
    )


def test_the_table_counts_epochs_as_the_progress_bar_does():
    """Slide DDPG(SimSR)+SAR (session 7) printed "kept epoch 0" over a table whose after
    column was not the input: the title counted from 0, and said "kept" of nothing kept."""
    from robustcheck.cli.fix import outcome_table
    from robustcheck.fix import Check, FixOutcome

    checks = [Check("none", None, 30.0, 0, 1)]
    kept = FixOutcome("a", "FetchReach-v4", "not fixed", checks, checks, defense="sar",
                      epochs=30, selected_epoch=0)  # fmt: skip
    assert "30 epoch(s), kept epoch 1)" in outcome_table(kept).title
    kept.why_nothing_written, kept.selected_epoch = "its clean return fell", 29
    assert "30 epoch(s), best epoch 30, not kept)" in outcome_table(kept).title


def test_epochs_that_keep_the_clean_return_rank_first():
    """Push DDPG+SCAA (session 4) kept an epoch 27 % below its clean return because its
    margin under attack was better: a maximin ranking allowed it."""
    from robustcheck.algos.rows import EpochRow
    from robustcheck.fix import score

    reqs = [Requirement(SCR, 9.9)]
    kept_clean = EpochRow(0, eval_return=11.3, req_returns=[5.0])  # attack margin -4.9
    gave_it_up = EpochRow(1, eval_return=8.5, req_returns=[7.6])  # attack -2.3, clean -2.6
    assert score(kept_clean, reqs, 11.06) > score(gave_it_up, reqs, 11.06)
    assert score(EpochRow(2, eval_return=12, req_returns=[10]), reqs, 11.06) >= 0  # fixed


def test_a_fix_stops_early_only_with_a_margin_over_every_threshold():
    """FetchReach DDPG+SAReg (session 11) stopped at epoch 7, whose held-out returns passed
    20.87 by 0.10, and failed on the verdict seeds (20.03): with the default 5 % margin the
    same log row no longer stops the fix, one 5 % above every threshold does, and a clean
    return under its floor never does."""
    from robustcheck.algos.callbacks import StopWhen
    from robustcheck.algos.rows import EpochRow
    from robustcheck.fix import FixConfig
    from robustcheck.fix.callbacks import fix_callbacks

    reqs = [Requirement(SCR, 20.87), Requirement("sa-pgd(eps=0.1)", 20.87)]
    bare = EpochRow(7, eval_return=30.17, req_returns=[20.97, 29.60])
    clear = EpochRow(8, eval_return=30.17, req_returns=[21.92, 29.60])
    clean_gave = EpochRow(9, eval_return=27.0, req_returns=[25.0, 29.60])

    evaluator = SimpleNamespace(reqs=reqs)  # all fix_callbacks reads of an evaluator

    def stops(margin: float, row: EpochRow) -> bool:
        callbacks = fix_callbacks(
            evaluator,  # type: ignore[arg-type]
            28.33,
            name="t",
            refit_critic_updates=0,
            eval_critic_updates=0,
            on_epoch=None,
            stop_margin=margin,
        )
        (stop,) = [c for c in callbacks.callbacks if isinstance(c, StopWhen)]
        return stop.done(row)

    margin = FixConfig().stop_margin
    assert margin == 0.05
    assert stops(0.0, bare) and not stops(margin, bare)
    assert stops(margin, clear) and not stops(0.0, clean_gave)


def test_stop_margin_reaches_the_config_and_old_plans_stay_resumable():
    """--stop-margin builds the config; a plan written before the field existed (it stopped
    at the first pass) equals the plan of --stop-margin 0, so such a fix still resumes."""
    from robustcheck.cli import build_parser
    from robustcheck.cli.fix import fix_config
    from robustcheck.fix import FixConfig

    args = build_parser().parse_args(["fix", ZOO, "--stop-margin", "0.1"])
    assert fix_config(args).stop_margin == 0.1
    assert "stop_margin" not in FixConfig(stop_margin=0.0).to_dict()
    assert FixConfig().to_dict()["stop_margin"] == 0.05
    with pytest.raises(UsageError, match="--stop-margin"):
        FixConfig(stop_margin=-0.1)


def test_fix_patience_stops_a_fine_tuning_going_nowhere_but_not_inside_the_sareg_ramp():
    """--patience reaches the fine-tuning's early stopping, which never stops before
    SAReg's ε ramp has ended; 0 (every plan before the field) runs the whole budget."""
    from dataclasses import replace

    from robustcheck.attacks import parse
    from robustcheck.cli import build_parser
    from robustcheck.cli.fix import fix_config
    from robustcheck.fix import FixConfig
    from robustcheck.fix.defense import choose_defense
    from robustcheck.fix.stage import fine_tuning_config

    args = build_parser().parse_args(["fix", ZOO, "--patience", "4", "--budget", "30"])
    cfg = fix_config(args)
    assert cfg.patience == 4 and "patience" not in FixConfig().to_dict()
    meta = {"algo": "ddpg"}
    sareg = choose_defense(meta, [parse("sa-pgd(eps=0.1)")], replace(cfg, defense="sareg"))
    tcfg = fine_tuning_config(cfg, sareg, refresh_q=False)
    assert (tcfg.patience, tcfg.min_epochs) == (4, 15)  # (ε ramps over half the budget)
    scaa = choose_defense(meta, [parse(SCR)], replace(cfg, defense="scaa"))
    assert fine_tuning_config(cfg, scaa, False).min_epochs == 0
    plain = fine_tuning_config(FixConfig(budget=30), sareg, False)
    assert (plain.patience, plain.min_epochs) == (0, 0)
    with pytest.raises(UsageError, match="patience"):
        FixConfig(patience=-1)


def test_a_plan_from_before_the_transfer_check_resumes_with_no_transfer_check(tmp_path):
    """--no-transfer-check reaches the config and leaves no trace in its plan, so a fix
    started before the check resumes with it; without it the refusal says so."""
    from robustcheck.cli import build_parser
    from robustcheck.cli.fix import fix_config
    from robustcheck.fix import FixConfig
    from robustcheck.fix.requirements import with_transfer
    from robustcheck.fix.workdir import fix_plan, resumed_before, write_plan

    args = build_parser().parse_args(["fix", ZOO, "--no-transfer-check"])
    assert fix_config(args).transfer_check is False
    assert "transfer_check" not in FixConfig(transfer_check=False).to_dict()
    reqs = [Requirement("sa-pgd(eps=0.1)", 20.0)]
    old = fix_plan(reqs, FixConfig(transfer_check=False))  # what such a fix recorded
    write_plan(tmp_path / "w", None, "abc", old, [], "robustcheck fix ...")
    assert resumed_before(tmp_path / "w", "abc", old) == []
    with pytest.raises(UsageError, match="resume it as it was with --no-transfer-check"):
        resumed_before(tmp_path / "w", "abc", fix_plan(with_transfer(reqs), FixConfig()))


def test_thresholds_on_the_selection_seeds_move_by_the_inputs_own_returns_there():
    """FetchReach GCSL + SAReg stopped after two epochs whose held-out SA-PGD (17.25) was
    5 % above the threshold, scaled by the clean returns (15.89), and left 13.44 on the
    verdict seeds (session 13). The input itself returns 16.21 under SA-PGD on the
    held-out seeds and 10.85 on the verdict seeds (measured): moved by that difference the
    held-out threshold is 19.81, and that epoch does not stop the fix."""
    from robustcheck.algos.rows import EpochRow
    from robustcheck.fix import FixConfig
    from robustcheck.fix.core import _selection
    from robustcheck.fix.evaluator import Evaluator
    from robustcheck.fix.outcome import Check
    from robustcheck.fix.selection import holds_with_margin

    class Measured(Evaluator):  # the input's returns by seed set, as measured
        def checks(self, agent):
            clean, sa_pgd = (22.69, 16.21) if self.reqs[0].seeds == (100,) else (20.64, 10.85)
            thr = self.reqs[0].min_return
            return [Check("none", None, clean, 0, 1), Check("sa-pgd", thr, sa_pgd, 0, 0)]

        def clean(self, agent):
            return self.checks(agent)[0]

    reqs = [Requirement("sa-pgd(eps=0.1)", 14.45, seeds=(0,))]
    ev = Measured("FetchReach-v4", reqs, 1, "cpu")
    before = ev.checks(None)
    said: list[str] = []
    cfg = FixConfig(select_seeds=(100,))
    selector, floor, thresholds = _selection(ev, None, cfg, 19.61, before, said.append)  # type: ignore[arg-type]
    assert thresholds == [pytest.approx(14.45 + 16.21 - 10.85)]  # (the outcome records them)
    assert selector.reqs[0].min_return == pytest.approx(19.81)
    assert selector.reqs[0].seeds == (100,) and floor == pytest.approx(0.95 * 22.69)
    assert "SA-PGD 14.45 → 19.81" in said[0]
    epoch1 = EpochRow(1, eval_return=22.51, req_returns=[17.25])
    assert holds_with_margin(epoch1, reqs, floor, 0.05)  # against 14.45 it would stop
    assert not holds_with_margin(epoch1, selector.reqs, floor, 0.05)
    plain, _, given = _selection(ev, None, FixConfig(select_seeds=(100,), calibrate=False),  # type: ignore[arg-type]
                                 19.61, before, said.append)  # fmt: skip
    assert plain.reqs[0].min_return == 14.45 and given == [14.45]
    assert "the thresholds as given (--no-calibrate)" in said[-1]
    with pytest.raises(ValueError, match="thresholds for"):
        ev.on_seeds((100,), [1.0, 2.0])
    assert "calibrate" not in FixConfig(calibrate=False).to_dict()  # older plans resume
    from robustcheck.cli import build_parser
    from robustcheck.cli.fix import fix_config

    assert not fix_config(build_parser().parse_args(["fix", ZOO, "--no-calibrate"])).calibrate


def test_select_seeds_choose_epochs_on_held_out_seeds(monkeypatch, tmp_path, small_reach_data):
    """Epochs are evaluated on --select-seeds; before/after on the requirement's own seeds."""
    from robustcheck import fix
    from robustcheck.fix.evaluator import Evaluator

    seen: list[tuple[str | None, tuple[int, ...]]] = []
    real = Evaluator._eval

    def spy(self, agent, attack, seeds, episodes):
        seen.append((None if attack is None else str(attack), tuple(seeds)))
        return real(self, agent, attack, seeds, episodes)

    monkeypatch.setattr(Evaluator, "_eval", spy)
    cfg = fix.FixConfig(budget=1, cycles=2, batches=5, batch_size=128, select_seeds=(7,))
    req = Requirement(SCR, 31.0, seeds=(0,), episodes=2)
    outcome = rc.fix_agent(ZOO, [req], tmp_path / "h.safetensors", cfg,
                           dataset=small_reach_data, workers=1, say=lambda _: None)  # fmt: skip
    assert outcome.status == "not fixed" and outcome.epochs == 1 and outcome.select_seeds == [7]
    # the next step it names: the defence from scratch on the agent's own recorded recipe
    recorded = shlex.split(Zoo.discover().entries()[ZOO]["train_command"])
    scratch = shlex.split(outcome.from_scratch or "")
    assert scratch[:2] == ["robustcheck", "train"] and outcome.algo == "ddpg+scaa"
    assert scratch[scratch.index("--algo") + 1] == "ddpg+scaa"
    assert scratch[scratch.index("--out") + 1] == str(tmp_path / "h.safetensors")
    for flag in ("--env", "--seed", "--threads"):
        assert scratch[scratch.index(flag) + 1] == recorded[recorded.index(flag) + 1]
    assert scratch[scratch.index("--dataset") + 1] == str(small_reach_data)  # what it used
    from robustcheck.cli.fix import outcome_table

    assert "chosen on seeds 7" in outcome_table(outcome).title
    # the verdict's own protocol is recorded with every check, and shown under the table
    assert {(tuple(c.seeds), c.episodes) for c in outcome.before + outcome.after} == {((0,), 2)}
    assert outcome.protocol == "seeds 0 × 2 episodes"
    caption = outcome_table(outcome).caption
    assert caption.startswith(
        "each evaluation: seeds 0 × 2 episodes (± over the episodes); ε in the normalised input"
    )
    before, input_on_select, epoch, after = seen[0:2], seen[2:4], seen[4:6], seen[6:8]
    assert before == after == [(None, (0,)), (SCR, (0,))]
    # the input on the selection seeds: their clean floor and the thresholds moved there
    assert input_on_select == epoch == [(None, (7,)), (SCR, (7,))]
    assert len(seen) == 8
    assert len(outcome.select_thresholds) == 1 and outcome.select_thresholds[0] != 31.0


@pytest.mark.parametrize("found", [False, True])
def test_the_from_scratch_command_runs_from_any_directory(monkeypatch, tmp_path, found):
    """Fine-tuned on its own rollouts, the agent's from-scratch line still trains on its
    recorded dataset: by its absolute path when it is here, else collected first by its
    recorded command (the recorded path is relative to the checkout it was trained in)."""
    from robustcheck import fix
    from robustcheck.fix import core

    data = tmp_path / "data"
    monkeypatch.setattr(core, "find_recorded", lambda parent, zoo: data if found else None)
    monkeypatch.chdir(tmp_path)
    cfg = fix.FixConfig(budget=1, cycles=1, batches=2, batch_size=64)
    req = Requirement(SCR, 31.0, seeds=(0,), episodes=1)
    outcome = rc.fix_agent(ZOO, [req], tmp_path / "h.safetensors", cfg, rollouts=4,
                           workers=1, say=lambda _: None)  # fmt: skip
    assert outcome.status == "not fixed" and outcome.from_scratch
    collect = Zoo.discover().entries()[ZOO]["collect_command"]
    line = outcome.from_scratch
    if found:
        words = shlex.split(line)
        assert words[:2] == ["robustcheck", "train"] and "&&" not in words
        assert words[words.index("--dataset") + 1] == str(data.resolve())
    else:
        first, train = line.split(" && ")
        assert first == collect and train.startswith("robustcheck train ")
        recorded = shlex.split(collect)[shlex.split(collect).index("--out") + 1]
        assert shlex.split(train)[shlex.split(train).index("--dataset") + 1] == recorded


def test_select_seeds_reach_the_config_from_the_cli():
    from robustcheck.cli import build_parser
    from robustcheck.cli.fix import fix_config

    args = build_parser().parse_args(["fix", ZOO, "--select-seeds", "100-102"])
    assert fix_config(args).select_seeds == (100, 101, 102)
    from robustcheck.fix import FixConfig

    with pytest.raises(UsageError, match="--select-seeds"):
        FixConfig(select_seeds=(-1,))


def test_known_failures_of_xfail_tests_are_left_out_unless_asked(capsys, tmp_path):
    from robustcheck.report import read_report

    rec = {"agent": ZOO, "env_id": "FetchReach-v4", "attack": SCR, "seeds": [0],
           "episodes": 2, "min_return": 20.0, "passed": False}  # fmt: skip
    report = tmp_path / "r.json"
    doc = {"version": 1, "evaluations": [rec | {"expected_failure": True}]}
    report.write_text(json.dumps(doc))
    assert read_report(report) == [] and len(read_report(report, include_xfail=True)) == 1
    code, _, err = run(capsys, "fix", "--from-report", str(report))
    assert code == 0 and "nothing to fix" in err and "--include-xfail" in err


def test_requirements_hold_attacks_and_record_their_spec():
    from robustcheck.attacks import SCRPGD

    req = Requirement("scr-pgd(eps=0.1, neg=s-g)", 25)
    assert req.attack == SCRPGD(eps=0.1, neg="s-g") == Requirement(req.attack, 25).attack
    assert req.to_dict() == {"attack": SCR, "min_return": 25, "seeds": [0], "episodes": 10}
    with pytest.raises(UsageError, match="eps"):
        Requirement("scr-pgd(eps=-1)", 25)


def test_fix_takes_a_loaded_agent_and_an_explicit_zoo(tmp_path, monkeypatch):
    """Names resolve through the Zoo passed in; nothing is written to the environment."""
    monkeypatch.delenv("ROBUSTCHECK_ZOO", raising=False)
    zoo = Zoo.discover()
    req = Requirement("uniform(eps=0.01)", 20.0, episodes=2)
    for agent in (zoo.load(ZOO), ZOO):
        out = tmp_path / "x.safetensors"
        outcome = rc.fix_agent(agent, [req], out, zoo=zoo, say=lambda _: None)
        assert outcome.status == "already robust" and outcome.agent == ZOO
        assert not out.exists() and not work_dir(out).exists()
        # the outcome says which file it measured (results_fix.measured_on matches on it)
        assert outcome.to_dict()["agent_sha256"] == zoo.entries()[ZOO]["sha256"]
    assert "ROBUSTCHECK_ZOO" not in os.environ  # (imported libraries set their own keys)
    with pytest.raises(UsageError, match="never overwrites its input"):
        rc.fix_agent(zoo.load(ZOO), [req], zoo.resolve(ZOO)[0], zoo=zoo)


# -- --defense auto, matched to the failing attacks; the smoothness regulariser --------------


@pytest.mark.parametrize(
    ("algo", "failing", "name", "why"),
    [
        ("ddpg", ["scr-pgd(neg=s-g)"], "scaa", "SCR-PGD <s,−g> failed (scaa)"),
        ("gcsl", ["sa-pgd", "sa-fgsm"], "sareg", "SA-PGD and SA-FGSM failed (sareg)"),
        ("gofar", ["uniform"], "sareg", "Uniform failed (sareg)"),
        ("ddpg", ["sa-pgd", "uniform", "scr-pgd(neg=s-g)"], "sareg+scaa",
         "SA-PGD and Uniform failed (sareg), SCR-PGD <s,−g> failed (scaa)"),
        ("gofar-simsr", ["scr-fgsm(neg=-s+g)"], "scaa+sar",
         "SimSR agent (sar), SCR-FGSM <−s,g> failed (scaa)"),
        ("ddpg-simsr", ["sa-fgsm"], "sar+sareg", "SimSR agent (sar), SA-FGSM failed (sareg)"),
        ("gcsl-simsr+sar", ["uniform", "scr-pgd(neg=-s-g)", "scr-fgsm(neg=-s-g)"],
         "sar+sareg+scaa",
         "SimSR agent (sar), Uniform failed (sareg), SCR-PGD <−s,−g> and SCR-FGSM <−s,−g> "
         "failed (scaa)"),
        ("ddpg+scaa", ["sa-pgd"], "sareg", "SA-PGD failed (sareg)"),  # the rule, not the past
    ],
)  # fmt: skip
def test_auto_matches_the_defence_to_the_failing_attacks(algo, failing, name, why):
    from robustcheck.algos import DEFENSES, AlgoName
    from robustcheck.attacks import parse
    from robustcheck.fix import FixConfig, auto_defense, choose_defense

    attacks = [parse(a) for a in failing]
    assert auto_defense(AlgoName.parse(algo), attacks) == (name, why)
    assert name in DEFENSES
    chosen = choose_defense({"algo": algo}, attacks, FixConfig())
    assert (chosen.name, chosen.reason) == (name, why)
    assert ("scaa" in name) == bool(chosen.train_attacks)
    assert ("sareg" in name) == (chosen.sareg is not None)
    # an explicit --defense is taken as given, with no reason
    explicit = choose_defense({"algo": algo}, attacks, FixConfig(defense="sareg"))
    assert explicit.name == "sareg" and explicit.reason == "" and explicit.sareg is not None


def test_sareg_trains_in_the_failing_attacks_threat_model():
    from robustcheck.attacks import parse
    from robustcheck.fix import FixConfig, choose_defense

    failing = [parse("sa-pgd(eps=0.05, target=both, eps_goal=0.2)"), parse("uniform(eps=0.05,"
               " target=both, eps_goal=0.2)"), parse("sa-fgsm(eps=0.1, space=raw)")]  # fmt: skip
    d = choose_defense({"algo": "gofar"}, failing, FixConfig(kappa=1.5, sareg_ramp=0.25))
    assert d.spec.name == "gofar+sareg" and d.sareg is not None
    balls = [(b.eps, b.target, b.space, b.eps_goal) for b in d.sareg.threats]
    assert balls == [(0.05, "both", "norm", 0.2), (0.1, "state", "raw", None)]
    assert d.sareg.kappa == 1.5 and d.sareg.ramp == (0.0, 0.25)
    with pytest.raises(UsageError, match="--kappa"):
        FixConfig(kappa=-1)
    with pytest.raises(UsageError, match="--sareg-ramp"):
        FixConfig(sareg_ramp=2)


SA = "sa-pgd(eps=0.1, target=state)"


@pytest.mark.parametrize("defense", ["sareg", "auto"])
def test_failing_sa_requirement_is_fixed_by_the_smoothness_regulariser(
    capsys, tmp_path, small_reach_data, defense
):
    """End to end on the zoo agent and real FetchReach, with a tiny budget: SA-PGD at
    ε = 0.1 fails (28.70 on seed 0 × 5 episodes); one epoch of 100 SAReg updates fixes it
    (``--stop-margin 0``: stop at that first pass; 5 % over 29.2 would take the budget)."""
    out = tmp_path / "hardened.safetensors"
    code, _, err = run(
        capsys, "fix", ZOO, "--attack", SA, "--min-return", "29.2", "--stop-margin", "0",
        "--seeds", "0", "--episodes", "5", "--defense", defense, "--dataset", small_reach_data,
        "--budget", "3", "--cycles", "5", "--batches", "20", "--batch-size", "256",
        "--workers", "1", "--threads", "1", "--out", str(out), "--json", str(tmp_path / "fix.json"),
    )  # fmt: skip
    assert code == 0, err
    doc = json.loads((tmp_path / "fix.json").read_text())
    assert doc["status"] == "fixed" and doc["defense"] == "sareg" and doc["algo"] == "ddpg+sareg"
    assert doc["before"][1]["mean"] < 29.2 <= doc["after"][1]["mean"] and doc["epochs"] == 1
    # and again through the input's critic, frozen: on the input the same numbers
    assert [c["attack"] for c in doc["before"]] == ["none", SA, SA]
    assert doc["before"][2]["mean"] == doc["before"][1]["mean"]
    assert doc["after"][2]["critic"].endswith("before the fix (ddpg critic), transferred")
    # each check names the critic it ran through: the input's, then the hardened agent's
    assert doc["before"][1]["critic"] == "ddpg critic"
    assert doc["after"][1]["critic"] == "ddpg critic (fine-tuned with the agent)"
    assert doc["after"][2]["mean"] >= 29.2
    assert doc["log"][0]["sareg_loss"] > 0
    # the epoch's margin (what the progress line shows): its lowest over threshold and floor
    row = doc["log"][0]
    assert row["margin"] == pytest.approx(
        min(row["eval_return"] - doc["clean_floor"], row["req0_return"] - 29.2)
    )
    assert row["margin"] >= 0  # the epoch that fixed it (selected on the same seeds)
    meta = load_tensors(out)[1]
    assert meta["algo"] == "ddpg+sareg" and meta["fix"]["defense"] == "sareg"
    # it records the data it was fine-tuned on (its own recipe), not its parent's recipe
    assert meta["dataset"]["origin"] == "given"
    assert meta["dataset"]["recipe"] == {"env_id": "FetchReach-v4"}
    assert meta["fix"]["sareg"] == {
        "balls": ["action-pgd(eps=0.1, target=state, steps=5, random_start=true)"],
        "kappa": 3.0, "ramp": [0.0, 0.5], "rows": 32,
    }  # fmt: skip
    if defense == "auto":
        assert "defence auto → sareg: SA-PGD failed (sareg)" in err
        assert doc["defense_reason"] == meta["fix"]["defense_reason"] == "SA-PGD failed (sareg)"
    else:
        assert "defence auto" not in err and doc["defense_reason"] is None
        assert "defense_reason" not in meta["fix"]


def test_the_recorded_recipe_drops_run_flags_and_own_outputs_and_refuses_no_command():
    from robustcheck.fix.scratch import from_scratch_command, recorded_train

    words = recorded_train("robustcheck train --env E --algo ddpg --plot old.png --resume "
                           "--seed 0 --plot=x.png --out a", ["--out", "b"])  # fmt: skip
    assert words == ["--env", "E", "--algo", "ddpg", "--seed", "0", "--out", "b"]
    assert recorded_train("robustcheck fix A --out b") is None  # a fix: no recipe
    assert recorded_train('robustcheck train --env "E') is None  # not a command line
    assert from_scratch_command(None, "ddpg+scaa", "x") is None


def test_an_earlier_best_attempt_in_the_way_is_named_as_such(tmp_path):
    from robustcheck.fix.workdir import check_paths

    out = tmp_path / "h.safetensors"
    best_attempt_path(out).write_bytes(b"x")  # a not-fixed run's output, not --out itself
    with pytest.raises(UsageError, match=r"best attempt of an earlier fix to --out .*h\.saf"):
        check_paths(None, out, resume=False, overwrite=False)
    assert check_paths(None, out, resume=False, overwrite=True) == work_dir(out)


def test_sar_on_an_agent_trained_without_simsr_says_it_adds_the_loss(tmp_path, small_reach_data):
    from robustcheck import fix

    said: list[str] = []
    cfg = fix.FixConfig(defense="sar", budget=1, cycles=1, batches=2, batch_size=64)
    req = Requirement(SCR, 31.0, seeds=(0,), episodes=1)
    outcome = rc.fix_agent(ZOO, [req], tmp_path / "h.safetensors", cfg,
                           dataset=small_reach_data, workers=1, say=said.append)  # fmt: skip
    assert outcome.algo == "ddpg-simsr+sar"
    assert any("not trained with: the fix adds it (ddpg-simsr+sar)" in m for m in said), said


def test_a_reports_env_kwargs_group_and_reach_the_fix():
    """Records of one agent on the same env id with other make kwargs are fixed apart,
    each on its own env (a report from before the kwargs were recorded reads as none)."""
    from robustcheck.report import group_failures

    rec = {"agent": "a", "env_id": "PointMaze_UMaze-v3", "attack": SCR, "seeds": [0],
           "episodes": 2, "min_return": 1.0, "passed": False}  # fmt: skip
    groups = group_failures(
        [rec, {**rec, "env_kwargs": {"continuing_task": False}}, {**rec, "env_kwargs": None}]
    )
    assert [g.env_kwargs for g in groups] == [None, {"continuing_task": False}]


def test_a_report_sets_aside_what_the_fixer_cannot_harden_and_fixes_the_rest():
    """A clean-return threshold, a success rate alone and an attack this process does not
    know are named in the agent's group; its attack failures are still fixed."""
    from robustcheck.report import group_failures

    rec = {"agent": ZOO, "env_id": "FetchReach-v4", "attack": SCR, "seeds": [0],
           "episodes": 2, "min_return": 20.0, "passed": False, "test": "t::scr"}  # fmt: skip
    (group,) = group_failures(
        [rec, {**rec, "attack": "none", "min_return": 25.0, "test": "t::clean"},
         {**rec, "min_return": None, "min_success": 1.0, "test": "t::success"},
         {**rec, "attack": "mine(eps=0.1)", "test": "t::custom"}]
    )  # fmt: skip
    assert [str(r.attack) for r in group.reqs] == [str(Requirement(SCR, 20.0).attack)]
    assert not group.problem
    why = dict(line.split(": ", 1) for line in group.skipped)
    assert list(why) == ["t::clean", "t::success", "t::custom"]
    assert "without any attack" in why["t::clean"] and "min_success" in why["t::success"]
    assert "mine" in why["t::custom"]
    (alone,) = group_failures([{**rec, "attack": "none", "min_return": 25.0}])
    assert alone.problem and "without any attack" in alone.problem and not alone.reqs


def test_a_fix_says_the_threat_model_its_checks_ran():
    """Each check keeps ε's space, the statistics behind it and the critic of an SA
    attack, and the outcome table's caption says them (before and after)."""
    from robustcheck.cli.fix import threat_caption
    from robustcheck.fix import FixOutcome
    from robustcheck.fix.evaluator import Evaluator

    reqs = [Requirement("sa-fgsm(eps=0.1)", 20.0, (0,), 1)]
    before = Evaluator("FetchReach-v4", reqs, 1, "cpu").checks(rc.load_agent(ZOO))
    clean, sa = before
    assert clean.space is None and sa.space == "norm" and sa.stats_source and sa.critic
    after = [clean, dataclasses.replace(sa, critic="its critic, refitted")]
    caption = threat_caption(FixOutcome(ZOO, "FetchReach-v4", "fixed", before, after=after))
    assert f"ε in the normalised input space (statistics: {sa.stats_source})" in caption
    assert f"before: {sa.critic}; after: its critic, refitted" in caption
    assert "seeds 0 × 1 episodes (± over the episodes)" in caption


def test_sa_requirements_are_checked_through_the_inputs_critic_too():
    """A hardened agent whose own critic went flat passes its own SA attacks (their
    gradient is zero) but not the same attacks through its input's critic, which the fix
    keeps frozen: the transferred requirement catches it. On the input itself both are
    the same evaluation."""
    import copy

    import torch

    from robustcheck.fix.evaluator import Evaluator
    from robustcheck.fix.requirements import with_transfer

    reqs = [Requirement("sa-pgd(eps=0.1)", 20.0, (0,), 3), Requirement(SCR, 20.0, (0,), 3)]
    both = with_transfer(reqs)
    assert [(str(r.attack), r.via_input_critic) for r in both] == [
        ("sa-pgd(eps=0.1, target=state)", False), (SCR, False),
        ("sa-pgd(eps=0.1, target=state)", True),
    ]  # fmt: skip
    assert with_transfer(both) == both and both[2].to_dict()["via_input_critic"] is True
    with pytest.raises(UsageError, match="uses no critic"):
        Requirement(SCR, 20.0, via_input_critic=True)
    with pytest.raises(ValueError, match="need input_critic"):
        Evaluator("FetchReach-v4", both, 1, "cpu")
    parent = rc.load_agent(ZOO)
    frozen = rc.LoadedAgent(copy.deepcopy(parent.agent), {"name": "input", "critic": "its"})
    ev = Evaluator("FetchReach-v4", both, 1, "cpu", input_critic=frozen)
    clean, own, _, via = ev.checks(parent)
    assert (via.mean, via.std) == (own.mean, own.std)  # the same critic, the same numbers
    assert via.critic == "critic of input (its), transferred" and own.critic == parent.critic
    flat = copy.deepcopy(parent.agent)
    with torch.no_grad():
        flat.critic.net[-1].weight.zero_()  # Q constant: no SA gradient through it
    _, own_flat, _, via_flat = ev.checks(rc.LoadedAgent(flat, {"name": "flat"}))
    assert own_flat.mean > via_flat.mean  # its own critic says nothing; the input's does
    assert own_flat.mean >= clean.mean - 1.0 > via_flat.mean  # (random start only)


def test_hardened_agents_of_a_report_get_distinct_names():
    """Two zoo agents of one algorithm (whose files share a stem), and one agent on two
    envs, would otherwise be written to one file, the second over the first."""
    from robustcheck.report import FailureGroup, fixed_names

    reach = FailureGroup(
        "FetchReach-v4/ddpg", "FetchReach-v4", "agents/FetchReach-v4/ddpg.safetensors", []
    )
    push = FailureGroup(
        "FetchPush-v4/ddpg", "FetchPush-v4", "agents/FetchPush-v4/ddpg.safetensors", []
    )
    zips = [FailureGroup("sac", "E-v0", f"{d}/sac.zip", []) for d in ("a", "b")]
    kw = FailureGroup("sac", "E-v0", "a/sac.zip", [], env_kwargs={"continuing_task": False})
    names = fixed_names([reach, push, *zips, kw])
    assert names[:2] == ["FetchReach-v4__ddpg.hardened.safetensors",
                         "FetchPush-v4__ddpg.hardened.safetensors"]  # fmt: skip
    assert len(set(names)) == 5 and all(n.startswith("sac-E-v0-") for n in names[2:])
    assert fixed_names(zips[:1]) == ["sac.hardened.safetensors"]


def test_recorded_data_that_cannot_be_had_is_refused_before_any_evaluation(tmp_path, monkeypatch):
    """A dataset that is gone, with no recipe to regenerate it: one line at once, not after
    minutes of before-checks."""
    from robustcheck.fix.evaluator import Evaluator

    agent, meta = load_agent_file(_agent_with_missing_dataset(tmp_path))
    meta["dataset"] = {"path": str(tmp_path / "gone")}  # (no recipe)
    save_agent(tmp_path / "norecipe.safetensors", agent, meta)
    monkeypatch.setattr(Evaluator, "_eval", lambda *a: pytest.fail("it evaluated first"))
    with pytest.raises(UsageError, match="is missing and its metadata has no recipe"):
        rc.fix_agent(str(tmp_path / "norecipe.safetensors"), [Requirement(SCR, 20.0)],
                     tmp_path / "h.safetensors", say=lambda _: None)  # fmt: skip
    assert not (tmp_path / "h.safetensors").exists()


def test_a_resume_must_name_the_env_and_data_its_before_checks_were_measured_on(tmp_path):
    """A resumed fix takes its plan's before-checks: with other env kwargs or other data
    they would be another fix's numbers. Plans from before these were recorded resume."""
    from robustcheck.fix import FixConfig
    from robustcheck.fix.workdir import fix_plan, resumed_before, write_plan

    reqs, cfg = [Requirement(SCR, 20.0)], FixConfig()
    env = {"id": "PointMaze_UMaze-v3", "kwargs": {"continuing_task": False}}
    data = {"dataset": "d", "rollouts": None, "rollout_noise": 0.2}
    work = tmp_path / "w.fixing"
    write_plan(work, None, "ab", fix_plan(reqs, cfg, env, data), [], "robustcheck fix ...")
    assert resumed_before(work, "ab", fix_plan(reqs, cfg, env, data)) == []
    for other, word in (({**env, "kwargs": {}}, "env"), (env, "fine-tuning data")):
        again = fix_plan(reqs, cfg, other, {**data, "dataset": "e"} if word != "env" else data)
        with pytest.raises(UsageError, match=f"started with another {word}"):
            resumed_before(work, "ab", again)
    old = tmp_path / "old.fixing"
    write_plan(old, None, "ab", fix_plan(reqs, cfg), [], None)
    assert resumed_before(old, "ab", fix_plan(reqs, cfg, env, data)) == []
    # ... and a fix stopped after its final write finishes only on the same env and data
    from robustcheck.fix.workdir import finished_fix

    agent, meta = load_agent_file(resolve(ZOO)[0])
    plan = fix_plan(reqs, cfg, env, data)
    meta = {**meta, "parent": {"sha256": "ab"},
            "fix": {"requirements": plan["requirements"], "config": plan["config"]}}  # fmt: skip
    meta = {k: v for k, v in meta.items() if k not in ("path", "sha256")}
    save_agent(tmp_path / "t.safetensors", agent, meta)
    target = tmp_path / "t.safetensors"
    assert finished_fix(work, target, {"env": env, "data": data})
    assert not finished_fix(work, target, {"env": {**env, "kwargs": {}}, "data": data})
    assert finished_fix(old, target, {"env": {**env, "kwargs": {}}, "data": data})  # (older)


def test_a_library_fix_config_is_checked_as_the_command_line_is():
    from robustcheck import fix

    bad_configs = [(dict(twins="triple"), "twins"), (dict(beta=-1.0), "beta"),
                   (dict(batch_size=0), "batch-size"), (dict(budget=1.5), "budget"),
                   (dict(seed=-3), "--fix-seed"), (dict(select_seeds="5-1"), "empty")]  # fmt: skip
    for bad, match in bad_configs:
        with pytest.raises(UsageError, match=match):
            fix.FixConfig(**bad)
    # the command line's spellings of one spec and a seed range read as it does
    cfg = fix.FixConfig(train_attacks=SCR, select_seeds="100-102")
    assert [str(a) for a in cfg.train_attacks] == [SCR] and cfg.select_seeds == (100, 101, 102)
