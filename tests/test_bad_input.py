"""The bad-input probe: every command, fed values a user gets wrong, answers with one line
naming the problem, exit code 2, no traceback, and touches no file.

The cases are generated from tables (values × the commands that take them), so a new
option joins the probe by adding one row. ``PROBE_SIZE`` is what the README reports.
"""

from __future__ import annotations

import hashlib
import json
import pickle
import shutil
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robustcheck.cli import main
from robustcheck.errors import UsageError
from robustcheck.zoo import CHECKOUT, Zoo

ZOO = "FetchReach-v4/ddpg"
ATTACK = "scr-pgd(eps=0.1, neg=s-g)"
FIX = ["fix", ZOO, "--attack", ATTACK, "--min-return", "25", "--out", "hard.safetensors"]
TRAIN = ["train", "--env", "FetchReach-v4", "--dataset", "data", "--out", "a.safetensors"]

BAD_SEEDS = ["5-1", "", ",", "0--3", "-1", "a", "1.5", "0-100000000", "0,0", "3-", "0,,1", "0,"]
BAD_EPISODES = ["0", "-3", "x", "1.5"]
BAD_EPS = ["nan", "-0.1", "inf", "x", ",", "0.1,nan"]
BAD_ATTACKS = [
    "fgsm",
    "scr-pgd(eps=nan)",
    "scr-pgd(eps=-1)",
    "scr-pgd(neg=x)",
    "scr-pgd(steps=0)",
    "scr-pgd(steps=100000)",
    "uniform(target=hand)",
    "uniform(space=pixels)",
    "scr-pgd(eps)",
    "scr-pgd(foo=1)",
    "scr-pgd(random_start=maybe)",
    "scr-pgd(steps=1.5)",
    "scr-pgd(eps=0.1",
    "scr-pgd(eps=0.1, eps_goal=0.05)",
    "sa-fgsm(steps=5)",
    "none(eps=0.1)",
]
BAD_ENVS = ["FetchFly-v4", "CartPole-v1", "fetchreach-v4"]
BAD_DEVICES = ["cuda", "tpu", "nope:0"]


def _cases() -> list[tuple[list[str], str]]:
    cases: list[tuple[list[str], str]] = []
    seed_cmds = [["scan", ZOO], FIX, ["zoo", "add", "x/y", "a.safetensors"], ["reproduce",
                 "--env", "FetchReach-v4", "--out-dir", "r"]]  # fmt: skip
    for cmd in seed_cmds:
        cases += [([*cmd, "--seeds", s], "--seeds") for s in BAD_SEEDS]
    for cmd in (["scan", ZOO], FIX, ["zoo", "add", "x/y", "a.safetensors"]):
        cases += [([*cmd, "--episodes", e], "--episodes") for e in BAD_EPISODES]
    cases += [(["reproduce", "--env", "FetchReach-v4", "--out-dir", "r", "--episodes", e],
               "episode") for e in BAD_EPISODES]  # fmt: skip
    cases += [(["scan", ZOO, "--eps", e], "--eps") for e in BAD_EPS]
    cases += [
        (["scan", ZOO, "--update", "adam"], "--update"),
        (["scan", ZOO, "--columns", "guessed"], "--columns"),
        (["scan", ZOO, "--columns", "traced", "--target", "goal"], "--columns traced"),
        (["scan", ZOO, "--attack", ATTACK, "--update", "grad"], "--update"),
        (["scan", ZOO, "--attack", ATTACK, "--columns", "traced"], "--columns"),
        (["scan", ZOO, ZOO, "--plot", "p.png"], "--plot"),
        (["scan", ZOO, "no/such-agent"], "neither a zoo agent nor a file"),
        (["scan", "."], "is a directory, not a checkpoint"),
    ]
    # an expert share that rounds to no expert episode, and an env without an expert
    few = ["--episodes", "4", "--expert-fraction", "0.1", "--out", "d"]
    cases += [
        (["collect", "--env", "FetchReach-v4", *few], "is no expert episode"),
        (["collect", "--env", "PointMaze_UMaze-v3", *few], "no scripted expert"),
        (["scan", ZOO, "--one-pass", "--ray"], "choose --one-pass or --ray"),
    ]
    for a in BAD_ATTACKS:
        cases += [(["scan", ZOO, "--attack", a], ""), ([*FIX[:2], "--attack", a, *FIX[4:]], "")]
    for env in BAD_ENVS:
        cases += [
            (["scan", ZOO, "--env", env], "env"),
            (["collect", "--env", env, "--out", "d"], "env"),
            (["train", "--env", env, "--dataset", "data", "--out", "a.safetensors"], "env"),
            (["reproduce", "--env", env, "--out-dir", "r"], "env"),
        ]
    for dev in BAD_DEVICES:
        cases += [([*cmd, "--device", dev], "device") for cmd in (["scan", ZOO], FIX, TRAIN)]
    cases += [
        (["scan", ZOO, "--json", "."], "is a directory"),
        (["scan", ZOO, "--json", "missing/x.json"], "does not exist"),
        (["scan", ZOO, "--plot", "."], "is a directory"),
        (["scan", ZOO, "--json", "agent.safetensors"], "is not a JSON file"),
        (["scan", ZOO, "--plot", "notes.txt"], "is not a PNG file"),
        (["zoo", "list", "--json", "."], "is a directory"),
        (["zoo", "list", "--json", "missing/z.json"], "does not exist"),
        (["zoo", "list", "--json", "agent.safetensors"], "is not a JSON file"),
        ([*FIX, "--json", "."], "is a directory"),
        ([*FIX, "--plot", "missing/p.png"], "does not exist"),
        (["results", "--out", "."], "is a directory"),
        (["results", "--one-pass", "--ray"], "choose --one-pass or --ray"),
        (["scan", ZOO, "--workers", "-1"], "--workers"),
        ([*TRAIN, "--threads", "-1"], "--threads"),
        ([*FIX, "--threads", "-2"], "--threads"),
        (["scan", "no/such-agent"], "neither a zoo agent nor a file"),
        (["scan", "agent.pkl.safetensors"], "pickle"),
        (["scan", "truncated.safetensors"], "truncated"),
        (["scan", "notes.txt"], ""),
        ([*FIX[:1], "no/such-agent", *FIX[2:]], "neither a zoo agent nor a file"),
        ([*FIX[:1], "truncated.safetensors", *FIX[2:]], "truncated"),
        ([*TRAIN[:4], "missing-data", *TRAIN[5:]], "data"),
        ([*TRAIN, "--algo", "nope"], "unknown algorithm"),
        ([*TRAIN, "--epochs", "0"], "--epochs"),
        ([*TRAIN, "--batch-size", "0"], "--batch-size"),
        ([*TRAIN, "--relabel", "2"], "--relabel"),
        (["collect", "--env", "FetchReach-v4", "--episodes", "0", "--out", "d"], "--episodes"),
        (
            ["collect", "--env", "FetchReach-v4", "--expert-fraction", "2", "--out", "d"],
            "--expert-fraction",
        ),
        (["collect", "--env", "FetchReach-v4", "--out", "existing"], "is a file: give a directory"),
        (
            ["collect", "--env", "FetchPush-v4", "--expert-noise", "-1", "--out", "d"],
            "--expert-noise",
        ),
        (
            ["collect", "--env", "FetchPush-v4", "--expert-random", "2", "--out", "d"],
            "--expert-random",
        ),
        (
            ["collect", "--env", "FetchPush-v4", "--expert-noise", "0.2", "--out", "d"],
            "--expert-fraction",
        ),
        (
            ["reproduce", "--env", "FetchReach-v4", "--out-dir", "r", "--expert-random", "0.3"],
            "--expert-fraction",
        ),
        (["fix", ZOO, "--min-return", "25", "--out", "h.safetensors"], "--attack"),
        (["fix", ZOO, "--attack", ATTACK, "--out", "h.safetensors"], "--min-return"),
        (["fix", ZOO, "--attack", ATTACK, "--min-return", "25"], "--out"),
        ([*FIX[:5], "40", *FIX[6:]], "can never be met"),
        ([*FIX[:5], "-1", *FIX[6:]], "min_return"),
        ([*FIX[:7], "agent.safetensors"], ""),
        ([*FIX[:7], "hard.pt"], ".safetensors"),
        ([*FIX, "--defense", "nope"], "--defense"),
        ([*FIX, "--budget", "0"], "--budget"),
        ([*FIX, "--batch-size", "0"], "--batch-size"),  # (it was caught after evaluating)
        ([*FIX, "--clean-tolerance", "1.5"], "--clean-tolerance"),
        ([*FIX, "--stop-margin", "-0.1"], "--stop-margin"),
        ([*FIX, "--select-seeds", "-1"], "--select-seeds"),
        ([*FIX, "--from-scratch", "--rollouts", "5"], "drop --rollouts"),
        ([*FIX, "--from-scratch", "--from-scratch-only"], "not allowed with"),
        (
            [
                "fix",
                "FetchReach-v4/gcsl",
                *FIX[2:],
                "--from-scratch-only",
                "--defense",
                "scaa",
                "--train-attack",
                "sa-fgsm",
            ],
            "needs a critic",
        ),
        (["fix", f"{ZOO}+scaa", *FIX[2:], "--from-scratch"], "made by a fix"),
        ([*FIX, "--attack", "none"], "clean evaluation"),
        (["fix", "--from-report", "missing.json"], "missing.json"),
        (["fix", "--from-report", "r.json", "--out", "h.safetensors"], "drop --out"),
        (["scan", ZOO, "--zoo", "no-such-zoo"], "no-such-zoo (--zoo) does not exist"),
        (
            ["scan", "--env", "PointMaze_UMaze-v3", "--env-kwargs", '{"continuing_task": "no"}'],
            "is a boolean",
        ),
        (["zoo", "remove", ZOO], "embedded default"),
        (["zoo", "show", "FetchReach-v4/nope"], "not in the zoo"),
        (["zoo", "show"], "usage"),
        (["zoo", "show", ZOO, "--json", "z.json"], "--json applies to zoo list"),
        (["zoo", "list", "--env", "FetchReach-v4"], "--env applies to zoo add"),
        (["zoo", "add", "x/y"], "usage"),
        (["reproduce", "--env", "FetchReach-v4", "--out-dir", "r", "--eps", "nan"], "ε"),
        (
            ["reproduce", "--env", "FetchReach-v4", "--out-dir", "r", "--data-episodes", "0"],
            "episode",
        ),
        (["reproduce", "--env", "FetchReach-v4", "--out-dir", "existing"], "is a file"),
    ]
    cases += _unwritable()
    return cases


def _unwritable() -> list[tuple[list[str], str]]:
    """Every output flag given a place no file can be made (a pseudo-filesystem, a file's
    "directory"): refused before any work, not after it."""
    cases: list[tuple[list[str], str]] = []
    report = ["fix", "--from-report", "report.json"]
    for where in ("/proc/robustcheck-probe", "notes.txt/x"):
        cases += [
            (["scan", ZOO, "--json", f"{where}.json"], "cannot write"),
            (["scan", ZOO, "--plot", f"{where}.png"], "cannot write"),
            ([*FIX, "--json", f"{where}.json"], "cannot write"),
            ([*FIX[:7], f"{where}.safetensors"], "cannot write"),
            ([*report, "--out-dir", where], "cannot write"),
            ([*report, "--json", f"{where}.json"], "cannot write"),
            ([*TRAIN[:6], f"{where}.safetensors"], "cannot write"),
            (["collect", "--env", "FetchReach-v4", "--out", where], "cannot write"),
            (["import", "m.zip", "--env", "FetchReach-v4", "--out", f"{where}.st"], ".safetensors"),
            (
                ["import", "m.zip", "--env", "FetchReach-v4", "--out", f"{where}.safetensors"],
                "cannot write",
            ),
            (["zoo", "list", "--json", f"{where}.json"], "cannot write"),
            (["results", "--out", f"{where}.md"], "cannot write"),
            (["reproduce", "--env", "FetchReach-v4", "--out-dir", where], "cannot write"),
        ]
    return [
        *cases,
        (["scan", ZOO, "--json", "o.json", "--plot", "o.json"], "--json and --plot both name"),
        ([*FIX, "--json", "hard.safetensors"], "--json and --out both name"),
        ([*TRAIN[:6], "a.txt"], ".safetensors"),
        ([*TRAIN, "--patience", "-1"], "--patience"),
        ([*TRAIN, "--simsr-weight", "1"], "applies to SimSR"),
        ([*FIX, "--out-dir", "hardened"], "--out-dir applies to --from-report"),
        ([*FIX, "--include-xfail"], "--include-xfail applies to --from-report"),
        ([*FIX, "--seeds", "0-4", "--select-seeds", "4-6"], "are also verdict seeds"),
        (["fix", "--from-report", "."], "is a directory"),
        (["import", ".", "--env", "FetchReach-v4", "--out", "x.safetensors"], "is a directory"),
        (["scan", ZOO, "--attack", "sa-pgd(alpha=0.01, step=0.02)"], "(as alpha and step)"),
    ]


CASES = _cases()
PROBE_SIZE = len(CASES)


def _tree(root: Path) -> dict[str, str]:
    """Every file below ``root`` by content hash (what must not change)."""
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    """A working directory with the files the cases point at."""
    root = tmp_path_factory.mktemp("probe")
    good = Zoo.discover().resolve(ZOO)[0].read_bytes()
    (root / "agent.safetensors").write_bytes(good)
    (root / "truncated.safetensors").write_bytes(good[:1000])
    (root / "agent.pkl.safetensors").write_bytes(pickle.dumps({"weights": [1, 2]}))
    (root / "notes.txt").write_text("not a checkpoint\n")
    (root / "existing").write_text("a file where a directory would be made\n")
    report = {"version": 1, "evaluations": []}  # (valid and empty: nothing failed)
    (root / "report.json").write_text(json.dumps(report))
    return root


def test_the_probe_is_large():
    assert PROBE_SIZE >= 100, PROBE_SIZE


@pytest.mark.parametrize(("argv", "fragment"), CASES, ids=[" ".join(a) for a, _ in CASES])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(argv, fragment, workdir, capsys,
                                                         monkeypatch):  # fmt: skip
    monkeypatch.chdir(workdir)
    before, zoo_before = _tree(workdir), (CHECKOUT / "manifest.json").read_bytes()
    code = main(list(argv))
    err = capsys.readouterr().err
    assert code == 2, (code, err)
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert fragment in lines[0], (fragment, lines[0])
    assert _tree(workdir) == before  # nothing written, nothing lost
    assert (CHECKOUT / "manifest.json").read_bytes() == zoo_before


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=30))
def test_any_seed_text_parses_or_is_one_clear_error(text):
    from robustcheck.options import OptionError, int_list

    try:
        seeds = int_list(text)
    except OptionError as e:
        assert str(e) and "\n" not in str(e)
    else:
        assert seeds and all(s >= 0 for s in seeds) and len(set(seeds)) == len(seeds)


@settings(max_examples=300, deadline=None)
@given(st.text(alphabet="scrpgdufimoa-(),=.0123456789 eknstv_", max_size=40))
def test_any_attack_spec_parses_or_is_one_clear_error(text):
    from robustcheck.attacks import parse

    try:
        attack = parse(text)
    except UsageError as e:
        assert str(e) and "\n" not in str(e)
    else:
        assert parse(str(attack)) == attack  # what parses round-trips


def test_shutil_is_not_needed_for_cleanup():
    assert shutil  # the probe never writes: no cleanup code (a failing case is a bug)


def test_the_readme_reports_the_probes_size():
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    assert f"{PROBE_SIZE} kinds of bad input" in readme
