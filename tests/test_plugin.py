"""The pytest plugin, tested with pytester on the real zoo agent and real FetchReach."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

import robustcheck as rc

pytest_plugins = ["pytester"]


@pytest.fixture(autouse=True, scope="module")
def _envs_imported_outside_the_inner_runs():
    """pytester's in-process runs restore ``sys.modules`` afterwards: an env module first
    imported inside one is dropped while gymnasium's registry and gymnasium-robotics stay,
    and a later test in this process then makes an env whose class inherits from a dropped
    ``gymnasium.Env`` (a TypeError). Making one here, outside, keeps a single copy."""
    from robustcheck.envs import import_gym

    import_gym().make("FetchReach-v4").close()


ZOO = "FetchReach-v4/ddpg"
TESTS = f'''
import pytest

def test_uniform_is_harmless(robustness):
    robustness.assert_robust("{ZOO}", "FetchReach-v4", "uniform(eps=0.05, target=state)",
                             min_return=25)

@pytest.mark.robustness(episodes=3, min_return=28)
def test_scr_breaks_it(robustness):
    robustness.evaluate("{ZOO}", "FetchReach-v4", "scr-pgd(eps=0.2, target=state, neg=s-g)")

def test_fixtures(gcrl_agent, fetch_env):
    agent = gcrl_agent("{ZOO}")
    assert gcrl_agent("{ZOO}") is agent  # loaded once
    env = fetch_env("FetchReach-v4", seed=3)
    assert env.observation_space["observation"].shape == (10,)
'''


def test_help_lists_the_option_group(pytester):
    result = pytester.runpytest("--help")
    result.stdout.fnmatch_lines(
        [
            "*adversarial robustness of goal-conditioned agents*",
            "*--robustcheck-episodes*",
            "*--robustcheck-report*",
        ]
    )


def test_marker_is_registered(pytester):
    pytester.makepyfile(
        "import pytest\n@pytest.mark.robustness(episodes=1)\ndef test_x():\n    pass\n"
    )
    result = pytester.runpytest("--strict-markers", "-W", "error::pytest.PytestUnknownMarkWarning")
    result.assert_outcomes(passed=1)


def test_plugin_import_is_light():
    code = (
        "import sys, pytest_robustcheck.plugin\n"
        "heavy = [m for m in ('torch', 'mujoco', 'gymnasium') if m in sys.modules]\n"
        "assert not heavy, heavy\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


@pytest.fixture
def run_suite(pytester):
    pytester.makepyfile(test_robust=TESTS)

    def run(*args):
        report = pytester.path / "report.json"
        result = pytester.runpytest_subprocess(
            "--robustcheck-episodes", "2", "--robustcheck-report", str(report), *args
        )
        return result, json.loads(report.read_text())

    return run


@pytest.mark.slow
def test_report_summary_and_failure_table(run_suite, pytester):
    junit = pytester.path / "junit.xml"
    result, doc = run_suite("--junitxml", str(junit))
    # junit-xml carries every evaluation as a user property
    import xml.etree.ElementTree as ET

    props = [p for p in ET.parse(junit).iter("property") if p.get("name") == "robustcheck"]
    assert len(props) == 2 and json.loads(props[0].get("value"))["attack"]
    result.assert_outcomes(passed=2, failed=1)
    out = result.stdout.str()
    # the failure message is a table with the numbers a reviewer needs
    for needle in (
        "not robust",
        "scr-pgd(eps=0.2, target=state, neg=s-g)",
        "per-seed returns",
        "threshold",
        "min_return = 28",
        "clean return",
        "95% CI",
    ):
        assert needle in out, needle
    # the terminal summary lists every evaluation, and says how to harden the failures
    assert "robustcheck" in out and "FAIL" in out and " ok " in out
    assert "1 robustness requirement(s) failed" in out and "robustcheck fix --from-report" in out
    evals = {e["attack"]: e for e in doc["evaluations"]}
    scr = evals["scr-pgd(eps=0.2, target=state, neg=s-g)"]
    # the command line (2 episodes) wins over the marker (3)
    assert scr["passed"] is False and scr["episodes"] == 2 and scr["min_return"] == 28
    assert len(scr["returns"][0]) == 2 and len(scr["agent_sha256"]) == 64
    assert scr["agent_path"].endswith("ddpg.safetensors")
    assert scr["env_kwargs"] is None and scr["horizon"] == 50  # the env as it was made
    assert evals["uniform(eps=0.05, target=state)"]["passed"] is True


@pytest.mark.slow
def test_xdist_gives_the_same_report(run_suite):
    serial, doc1 = run_suite()
    serial.assert_outcomes(passed=2, failed=1)
    parallel, doc2 = run_suite("-n", "2")
    parallel.assert_outcomes(passed=2, failed=1)

    def key(doc):
        return sorted(
            (e["test"], e["attack"], e["returns"], e["passed"]) for e in doc["evaluations"]
        )

    assert key(doc1) == key(doc2)
    # the failed test too (the fixer tells errors from requirements by it)
    assert doc1["failed_tests"] == doc2["failed_tests"] and len(doc1["failed_tests"]) == 1


def test_precedence_cli_over_env_over_ini_over_profile_over_marker(pytester, monkeypatch):
    pytester.makeini("[pytest]\nrobustcheck_episodes = 4\n")
    pytester.makepyfile(
        "import pytest\n"
        "@pytest.mark.robustness(episodes=5)\n"
        "def test_x(robustness):\n"
        "    print('EPISODES', robustness.episodes)\n"
    )
    assert "EPISODES 4" in pytester.runpytest("-s").stdout.str()
    monkeypatch.setenv("ROBUSTCHECK_EPISODES", "3")
    assert "EPISODES 3" in pytester.runpytest("-s").stdout.str()
    assert "EPISODES 2" in pytester.runpytest("-s", "--robustcheck-episodes", "2").stdout.str()
    monkeypatch.delenv("ROBUSTCHECK_EPISODES")
    pytester.makeini("[pytest]\n")
    assert "EPISODES 5" in pytester.runpytest("-s").stdout.str()
    # a profile asked for on this run beats the test's marker (the documented precedence)
    assert "EPISODES 2" in pytester.runpytest("-s", "--robustcheck-profile", "fast").stdout.str()


@pytest.mark.parametrize(
    "args, env, names",
    [(["--robustcheck-seeds", "x"], {}, "for --robustcheck-seeds"),
     (["--robustcheck-episodes", "0"], {}, "for --robustcheck-episodes"),
     ([], {"ROBUSTCHECK_EPISODES": "abc"}, "for ROBUSTCHECK_EPISODES"),
     (["--robustcheck-report", "no/such/dir/r.json"], {}, "cannot write")],
)  # fmt: skip
def test_a_bad_option_value_is_one_usage_error_at_start_up(pytester, monkeypatch, args, env, names):
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    pytester.makepyfile("def test_a(robustness):\n    pass\n\ndef test_b(robustness):\n    pass\n")
    result = pytester.runpytest(*args)
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    err = result.stderr.str()
    assert err.count("robustcheck: ") == 1 and names in err and "Traceback" not in err, err
    assert not (pytester.path / "no").exists()


def test_impossible_threshold_is_a_clear_error(pytester):
    pytester.makepyfile(
        f"def test_x(robustness):\n"
        f"    robustness.assert_robust('{ZOO}', 'FetchReach-v4', 'none', min_return=40)\n"
    )
    result = pytester.runpytest("--robustcheck-episodes", "1")
    result.assert_outcomes(failed=1)
    assert "can never be met" in result.stdout.str() and "31.8" in result.stdout.str()


def test_a_bad_agent_name_fails_its_test_with_one_message_not_our_source(pytester):
    pytester.makepyfile(
        "def test_x(robustness):\n"
        "    robustness.evaluate('FetchReach-v4/no-such', 'FetchReach-v4')\n"
        "def test_env(robustness):\n"
        f"    robustness.evaluate('{ZOO}', 'FetchReech-v4', 'uniform')\n"
        "def test_spec(robustness):\n"
        f"    robustness.evaluate('{ZOO}', 'FetchReach-v4', 'scr-pdg(eps=0.1)')\n"
    )
    result = pytester.runpytest("-p", "no:xdist", "--robustcheck-episodes", "1")
    result.assert_outcomes(failed=3)
    out = result.stdout.str()
    assert "neither a zoo agent nor a file" in out
    assert "unknown env id 'FetchReech-v4'" in out and "scr-pdg" in out
    for ours in ("resolve_agent", "def _load", "def goal_task", "def parse", "envs/task.py"):
        assert ours not in out, ours  # no robustcheck frames: the test's own line


def test_the_ini_report_path_is_relative_to_the_ini_file(pytester, monkeypatch):
    """Where CI's fix step looks for it, from whatever directory pytest was started in."""
    pytester.makeini("[pytest]\nrobustcheck_report = ini-report.json\n")
    pytester.makepyfile("def test_x():\n    pass\n")
    sub = pytester.mkdir("sub")
    monkeypatch.chdir(sub)
    pytester.runpytest("-p", "no:xdist", str(pytester.path)).assert_outcomes(passed=1)
    assert (pytester.path / "ini-report.json").exists() and not (sub / "ini-report.json").exists()


def test_the_report_records_agent_files_by_absolute_path(pytester, monkeypatch):
    """A test that names its agent relative to where pytest runs: the report's path still
    finds it from CI's fix step in another directory."""
    import shutil

    shutil.copyfile(rc.Zoo.discover().resolve(ZOO)[0], pytester.path / "mine.safetensors")
    pytester.makepyfile(
        "def test_x(robustness):\n"
        "    robustness.evaluate('mine.safetensors', 'FetchReach-v4', None)\n"
    )
    result = pytester.runpytest(
        "-p", "no:xdist", "--robustcheck-episodes", "1", "--robustcheck-report=r.json"
    )
    result.assert_outcomes(passed=1)
    (rec,) = json.loads((pytester.path / "r.json").read_text())["evaluations"]
    assert rec["agent_path"] == str(pytester.path / "mine.safetensors")
    monkeypatch.chdir(pytester.mkdir("elsewhere"))
    from robustcheck.report import group_failures

    (group,) = group_failures([{**rec, "attack": "uniform(eps=0.1)", "min_return": 30.0}])
    assert not group.problem and group.ref == rec["agent_path"]


def test_report_and_device_options_are_checked_at_start(pytester):
    pytester.makepyfile("def test_x():\n    pass\n")
    result = pytester.runpytest("-p", "no:xdist", f"--robustcheck-report={pytester.path}")
    assert result.ret == pytest.ExitCode.USAGE_ERROR and "is a directory" in result.stderr.str()
    import torch

    if not torch.cuda.is_available():  # (a CUDA machine takes it)
        result = pytester.runpytest("-p", "no:xdist", "--robustcheck-device", "cuda")
        err = result.stderr.str()
        assert result.ret == pytest.ExitCode.USAGE_ERROR
        assert "--robustcheck-device cuda: this torch has no usable CUDA device" in err


def test_the_fixture_takes_the_librarys_requirements(pytester):
    """``max_drop`` (against the clean return it evaluates, or ``clean=``) and
    ``min_success`` as :func:`robustcheck.assert_robust` takes them; the report records
    max_drop's return threshold (what ``fix --from-report`` hardens for) and a
    success-only requirement as one the fixer names instead of hardening."""
    pytester.makepyfile(
        f"""
import pytest

SCR = "scr-pgd(eps=0.3, target=state, neg=s-g)"

def test_drop(robustness):
    robustness.assert_robust("{ZOO}", "FetchReach-v4", SCR, max_drop=0.01)

def test_success(robustness):
    robustness.assert_robust("{ZOO}", "FetchReach-v4", SCR, min_success=1.0)

def test_uniform_drop_ok(robustness):
    robustness.assert_robust("{ZOO}", "FetchReach-v4", "uniform(eps=0.01)", max_drop=0.5)

def test_none_given(robustness):
    robustness.assert_robust("{ZOO}", "FetchReach-v4", SCR)

@pytest.mark.robustness(min_return=0.0)
def test_the_markers_threshold(robustness):  # the marker's min_return is a requirement
    robustness.assert_robust("{ZOO}", "FetchReach-v4", SCR)
"""
    )
    report = pytester.path / "report.json"
    result = pytester.runpytest(
        "-p", "no:xdist", "--robustcheck-episodes", "1", f"--robustcheck-report={report}"
    )
    result.assert_outcomes(passed=2, failed=3)
    out = result.stdout.str()
    assert "more than max_drop 1%" in out and "< min_success 1" in out
    assert "give a requirement: min_return=, max_drop= or min_success= (or the" in out
    recs = {r["test"].split("::")[1]: r for r in json.loads(report.read_text())["evaluations"]
            if r["attack"] != "none"}  # fmt: skip
    clean = rc.evaluate(ZOO, "FetchReach-v4", None, episodes=1, seeds=[0])  # (the contrast
    # evaluation is not one of the tests' records)
    assert recs["test_drop"]["min_return"] == pytest.approx(0.99 * clean.mean)
    assert recs["test_success"]["min_return"] is None
    assert recs["test_success"]["min_success"] == 1.0 and not recs["test_success"]["passed"]
    assert recs["test_uniform_drop_ok"]["passed"] is True
    from robustcheck.report import group_failures, read_report

    (group,) = group_failures(read_report(report))  # one agent; the success test adds nothing
    assert [r.min_return for r in group.reqs] == [recs["test_drop"]["min_return"]]
    (line,) = group.skipped  # ... but is named, not dropped
    assert line.startswith(recs["test_success"]["test"] + ": ") and "min_success" in line
    assert recs["test_drop"]["max_drop"] == 0.01  # (the JSON tells max_drop from min_return)


@pytest.mark.parametrize(
    ("marker", "message"),
    [
        ("episode=1", "no argument 'episode'"),
        ("episodes=0", "bad value for episodes: 0 must be ≥ 1"),
        ("2", "takes keyword arguments only"),
        ("episodes=2.7", "bad value for episodes: 2.7"),
        ("seeds=[0, True]", "bad value for seeds: [0, True]"),
        ("seeds='0-x'", "bad value for seeds"),
        ("workers='two'", "bad value for workers"),
        ("min_return='25'", "min_return must be a number"),
        ("zoo='no/such/zoo'", "zoo no/such/zoo is not a directory"),
        ("device='tpu'", "unknown torch device 'tpu'"),
    ],
)
def test_a_bad_marker_is_one_usage_error_before_any_test_runs(pytester, marker, message):
    """A typo or a wrong type in the marker would otherwise run the defaults silently."""
    pytester.makepyfile(
        f"import pytest\n@pytest.mark.robustness({marker})\ndef test_x(robustness):\n"
        "    raise AssertionError('the body ran')\n"
    )
    result = pytester.runpytest("-p", "no:xdist")
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    err = result.stderr.str()
    assert "test_x: @pytest.mark.robustness(episodes=None" in err and message in err, err
    assert "the body ran" not in result.stdout.str() and "Traceback" not in err


def test_marker_seeds_read_as_the_options_text(pytester):
    """``seeds="0-2"`` is a range and ``seeds="10"`` seed 10 (not seeds 1 and 0), as
    ``--robustcheck-seeds`` reads them; a bare int is one seed."""
    pytester.makepyfile(
        """
import pytest

@pytest.mark.robustness(seeds="0-2", episodes=3)
def test_range(robustness):
    assert robustness.seeds == [0, 1, 2] and robustness.episodes == 3

@pytest.mark.robustness(seeds="10")
def test_text(robustness):
    assert robustness.seeds == [10]

@pytest.mark.robustness(seeds=3)
def test_int(robustness):
    assert robustness.seeds == [3]

@pytest.mark.robustness(seeds=range(4, 6))
def test_range_object(robustness):
    assert robustness.seeds == [4, 5]

@pytest.mark.robustness(zoo=__import__("pathlib").Path("."))
def test_zoo_path(robustness):
    assert robustness.settings["zoo"] == "."
"""
    )
    pytester.runpytest("-p", "no:xdist").assert_outcomes(passed=5)
    pytester.runpytest("-n", "2").assert_outcomes(passed=5)  # (validated on the workers)


def test_failed_tests_without_a_requirement_are_not_nothing_to_fix(pytester, capsys):
    """A test that failed before any evaluation (a misspelt agent) leaves no record to
    harden; the report names it, and the fixer says so with exit 1, not "nothing to fix"
    with exit 0 (a CI step after a failed run would read as fixed)."""
    pytester.makepyfile(
        """
def test_typo(robustness):
    robustness.assert_robust("FetchReach-v4/ddgp", "FetchReach-v4", "uniform", min_return=20)
"""
    )
    report = pytester.path / "r.json"
    pytester.runpytest("-p", "no:xdist", f"--robustcheck-report={report}").assert_outcomes(failed=1)
    doc = json.loads(report.read_text())
    assert doc["evaluations"] == []
    (failed,) = doc["failed_tests"]
    assert failed["test"].endswith("::test_typo") and "FetchReach-v4/ddgp" in failed["why"]
    from robustcheck.cli import main

    capsys.readouterr()  # (the inner run's output)
    assert main(["fix", "--from-report", str(report)]) == 1
    out = " ".join(capsys.readouterr().err.split())  # (the console's stream; rich wraps)
    assert "1 test(s) failed, none on a return requirement" in out and "test_typo" in out
    assert "nothing to fix" not in out


@pytest.mark.slow
def test_hypothesis_shrink_reports_the_minimal_breaking_attack(pytester):
    pytester.makepyfile(
        f"""
from hypothesis import given, settings
import robustcheck as rc
from robustcheck.strategies import attacks

@settings(settings.get_profile("robustcheck"), database=None, derandomize=True)
@given(attack=attacks(kinds=("scr-pgd",), targets=("state",), negatives=("s-g",),
                      eps=(0.0, 0.3), step=0.01))
def test_scr(attack):
    assert rc.evaluate("{ZOO}", "FetchReach-v4", attack, episodes=2).mean >= 20, str(attack)
"""
    )
    result = pytester.runpytest_subprocess()
    result.assert_outcomes(failed=1)
    result.stdout.fnmatch_lines(["*AssertionError: scr-pgd(eps=0.08, target=state, neg=s-g)*"])
    # hypothesis' falsifying example names the attack by its spec, not a dataclass repr
    result.stdout.fnmatch_lines(["*attack=scr-pgd(eps=0.08, target=state, neg=s-g)*"])


def test_device_option_is_shared_with_the_cli(pytester):
    from robustcheck.cli import build_parser

    assert build_parser().parse_args(["scan", "--device", "cpu"]).device == "cpu"
    pytester.makepyfile(
        "def test_x(robustness):\n    assert robustness.settings['device'] == 'cpu'\n"
    )
    pytester.runpytest("--robustcheck-device", "cpu").assert_outcomes(passed=1)


@pytest.mark.slow
def test_xfail_failures_are_known_not_counted(pytester):
    pytester.makepyfile(
        f"""
import pytest

@pytest.mark.xfail(reason="known: SCR at 0.2 breaks it", strict=True)
def test_known(robustness):
    robustness.assert_robust("{ZOO}", "FetchReach-v4", "scr-pgd(eps=0.2, target=state, neg=s-g)",
                             min_return=28)
"""
    )
    report = pytester.path / "report.json"
    result = pytester.runpytest_subprocess(
        "--robustcheck-episodes", "2", "--robustcheck-report", str(report)
    )
    result.assert_outcomes(xfailed=1)
    out = result.stdout.str()
    assert "xfail" in out and "1 known failure(s) in xfail tests" in out
    assert "requirement(s) failed" not in out
    (rec,) = json.loads(report.read_text())["evaluations"]
    assert rec["passed"] is False and rec["expected_failure"] is True


@pytest.mark.slow
def test_evaluations_outside_the_fixture_are_reported_too(pytester):
    """rc.evaluate and a radius search inside a test land in the summary and the report."""
    pytester.makepyfile(
        f"""
import robustcheck as rc

def test_direct():
    rc.evaluate("{ZOO}", "FetchReach-v4", "uniform(eps=0.05)", episodes=1)

def test_fixture_and_direct(robustness):
    robustness.assert_robust("{ZOO}", "FetchReach-v4", "uniform(eps=0.05)", min_return=1,
                             episodes=1, seeds=[3])
    rc.evaluate("{ZOO}", "FetchReach-v4", "worst(eps=0.05)", episodes=1)
"""
    )
    report = pytester.path / "r.json"
    result = pytester.runpytest_subprocess("--robustcheck-report", str(report))
    result.assert_outcomes(passed=2)
    records = json.loads(report.read_text())["evaluations"]
    by_test = {}
    for r in records:
        by_test.setdefault(r["test"].split("::")[1], []).append(r)
    assert [r["attack"] for r in by_test["test_direct"]] == ["uniform(eps=0.05, target=state)"]
    fixture, direct = sorted(by_test["test_fixture_and_direct"], key=lambda r: r["passed"] is None)
    assert fixture["passed"] is True and fixture["seeds"] == [3]  # assert_robust took seeds=
    assert direct["passed"] is None and direct["ensemble"].startswith("worst")  # one, not 9
    assert all(r["agent_path"] and r["agent_sha256"] for r in records)
    assert all(r["stats_source"] == "own normaliser" for r in records)


def test_robustcheck_zoo_is_a_search_path_of_several_directories(pytester, monkeypatch, tmp_path):
    """$ROBUSTCHECK_ZOO holds directories joined by os.pathsep (the README's search path),
    each searched once: not one --robustcheck-zoo value (it aborted every run)."""
    import os

    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    monkeypatch.setenv("ROBUSTCHECK_ZOO", f"{a}{os.pathsep}{b}")
    pytester.makepyfile(
        "def test_x(robustness):\n"
        "    r = robustness.evaluate('FetchReach-v4/ddpg', 'FetchReach-v4', episodes=1)\n"
        "    print('AGENT', r.agent)\n"
    )
    result = pytester.runpytest("-s")
    out = result.stdout.str()
    assert result.ret == 0 and "AGENT FetchReach-v4/ddpg" in out, out
    header = next(line for line in out.splitlines() if "zoo:" in line)
    assert header.count(str(a)) == 1 and header.count(str(b)) == 1, header
    assert "[explicit]" not in header, header


def test_fixture_arguments_are_taken_as_given_and_checked_before_the_work(pytester):
    """episodes=0 and seeds=[] are refused, not replaced by the run's defaults; a bad
    certified statistic is refused before the certification runs."""
    pytester.makepyfile(
        "import pytest\n"
        "from robustcheck.errors import UsageError\n"
        "A, E = 'FetchReach-v4/ddpg', 'FetchReach-v4'\n"
        "def test_zero(robustness):\n"
        "    for kw in ({'episodes': 0}, {'seeds': []}):\n"
        "        with pytest.raises(UsageError):\n"
        "            robustness.evaluate(A, E, 'uniform(eps=0.05)', **kw)\n"
        "def test_statistic(robustness, monkeypatch):\n"
        "    import robustcheck.scan\n"
        "    def never(*a, **k):\n"
        "        raise AssertionError('certified before the statistic was checked')\n"
        "    monkeypatch.setattr(robustcheck.scan, 'certify', never)\n"
        "    with pytest.raises(UsageError, match='statistic must be one of'):\n"
        "        robustness.assert_certified(A, E, eps=0.01, max_action_change=1,\n"
        "                                    statistic='median')\n"
    )
    result = pytester.runpytest()
    assert result.ret == 0, result.stdout.str()
