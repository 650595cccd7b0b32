"""``fix`` for any agent: a stable-baselines3 zip fine-tuned on its own noisy rollouts
(collected once, cached) and handed back as a checkpoint and as an SB3 zip; an agent
object; the threat model kept through the fix and recorded; mixed ``--from-report``
reports.

The fix runs use the SB3 SAC+HER agent committed in ``agents/sb3`` (trained by SB3 with
the command in its JSON, success 1.00): a random-weight SB3 agent returns 0 before and
after any short fine-tuning, so it has nothing a fix could improve. Random-weight SB3
models created by the tests cover conversion and export (``test_foreign_agents.py``).
"""

from __future__ import annotations

import json
import shutil
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

import robustcheck as rc
from robustcheck import agents
from robustcheck.agent import InputStats
from robustcheck.checkpoint import file_sha256, load_tensors
from robustcheck.cli import main
from robustcheck.envs import import_gym
from robustcheck.errors import UsageError
from robustcheck.fix import Requirement, fine_tuning_data

ENV = "FetchReach-v4"
SB3_AGENT = Path(__file__).resolve().parents[1] / "agents" / "sb3" / "FetchReach-v4-sac-her.zip"
# Measured on this agent: 4.25 before, 28.85 after one 50-update SCAA epoch (seed 0, 3 eps).
SCR = "scr-pgd(eps=0.3, neg=-s+g)"
TINY = ["--budget", "2", "--cycles", "5", "--batches", "10", "--batch-size", "128",
        "--episodes", "3", "--seeds", "0", "--rollouts", "30", "--workers", "1"]  # fmt: skip


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def sb3_zip(tmp_path):
    pytest.importorskip("stable_baselines3")
    path = tmp_path / "sac.zip"
    shutil.copyfile(SB3_AGENT, path)
    return path


@pytest.mark.slow
def test_fix_an_sb3_zip_gives_a_checkpoint_and_an_sb3_zip(capsys, tmp_path, sb3_zip):
    sb3 = pytest.importorskip("stable_baselines3")
    sha = file_sha256(sb3_zip)
    out = tmp_path / "hard.safetensors"
    code, _, err = run(capsys, "fix", sb3_zip, "--env", ENV, "--attack", SCR, "--min-return",
                       "25", *TINY, "--export", "sb3", "--out", out)  # fmt: skip
    assert code == 0, err[-2000:]
    assert "its own rollouts" in err or "noisy rollouts" in err
    assert file_sha256(sb3_zip) == sha  # the input is only read
    exported = out.with_suffix(".zip")
    assert out.exists() and exported.exists()

    # the checkpoint: its data, its parent, its threat model
    meta = load_tensors(out)[1]
    assert meta["dataset"]["origin"] == "rollouts" and meta["parent"]["sha256"] == sha
    assert meta["fix"]["status"] == "fixed" and meta["algo"].startswith("gcsl")
    hardened = agents.load(out)
    own = InputStats.own(hardened.agent)
    assert own is not None and "clean rollouts of sac" in own.source
    parent = agents.load(sb3_zip, ENV)
    from robustcheck.evaluation import rollout_stats

    before_stats = rollout_stats(parent, ENV)
    assert torch.allclose(own.s_std, before_stats.s_std)  # the parent's, not its own new ones
    assert Path(meta["dataset"]["path"]).parent.name == "datasets"  # in robustcheck's cache

    # the SB3 zip: SB3 loads it and acts as the hardened checkpoint; only the policy changed
    env = import_gym().make(ENV)
    model = sb3.SAC.load(exported, env=env, device="cpu")
    obs, _ = env.reset(seed=4)
    a_sb3, _ = model.predict(obs, deterministic=True)
    s, g = (torch.as_tensor(obs[k])[None] for k in ("observation", "desired_goal"))
    with torch.no_grad():
        a_rc = hardened.agent.act(s, g).numpy()[0]
        a_old = parent.agent.act(s, g).numpy()[0]
    np.testing.assert_allclose(a_sb3, a_rc, atol=1e-5)
    assert np.abs(a_rc - a_old).max() > 1e-4  # the new weights, not the old ones
    with zipfile.ZipFile(sb3_zip) as a, zipfile.ZipFile(exported) as b:
        assert a.namelist() == b.namelist()
        assert all(a.read(n) == b.read(n) for n in a.namelist() if n != "policy.pth")

    # a second fix of the same agent reuses the cached rollouts
    again = tmp_path / "again.safetensors"
    code, _, err = run(capsys, "fix", sb3_zip, "--env", ENV, "--attack", SCR, "--min-return",
                       "25", *TINY, "--out", again)  # fmt: skip
    assert code == 0 and "reusing the cached dataset" in err
    assert load_tensors(again)[1]["dataset"]["path"] == meta["dataset"]["path"]


def test_export_needs_an_sb3_zip_input_and_is_checked_before_any_work(capsys, tmp_path):
    out = tmp_path / "h.safetensors"
    code, _, err = run(capsys, "fix", "FetchReach-v4/ddpg", "--attack", SCR, "--min-return",
                       "25", "--export", "sb3", "--out", out)  # fmt: skip
    assert code == 2 and "--export sb3" in err and "Traceback" not in err
    assert "evaluating" not in err and list(tmp_path.iterdir()) == []


def test_export_refuses_an_existing_zip_before_any_work(capsys, tmp_path, sb3_zip):
    out = tmp_path / "h.safetensors"
    out.with_suffix(".zip").write_bytes(b"mine")
    code, _, err = run(capsys, "fix", sb3_zip, "--env", ENV, "--attack", SCR, "--min-return",
                       "25", "--export", "sb3", "--out", out)  # fmt: skip
    assert code == 2 and "already exists" in err and "evaluating" not in err
    assert out.with_suffix(".zip").read_bytes() == b"mine"


@pytest.mark.parametrize(
    "extra, msg",
    [
        (["--rollouts", "0"], "--rollouts must be at least 1"),
        (["--rollout-noise", "nan"], "--rollout-noise"),
        (["--rollouts", "5", "--dataset", "."], "give one"),
        (["--dataset", "no/such-v0"], "no dataset no/such-v0"),
        (["--algo", "td3"], "td3"),
        (["--algo", "gcsl+scaa"], "--defense"),
    ],
)
def test_bad_data_and_algorithm_options_are_refused_before_any_work(capsys, tmp_path, extra, msg):
    out = tmp_path / "h.safetensors"
    code, _, err = run(capsys, "fix", "FetchReach-v4/ddpg", "--attack", SCR, "--min-return",
                       "25", *extra, "--out", out)  # fmt: skip
    assert code == 2 and msg in err and "Traceback" not in err, err
    assert "evaluating" not in err and list(tmp_path.iterdir()) == []


def test_fix_takes_an_agent_object(tmp_path):
    """A torch actor (no file, no metadata): the env comes from the caller; an already
    robust one writes nothing; an object with no MLP form is one clear error."""
    net = nn.Sequential(nn.Linear(13, 16), nn.ReLU(), nn.Linear(16, 4), nn.Tanh())
    actor = agents.from_torch(net, obs_dim=10, goal_dim=3)
    req = Requirement("uniform(eps=0.01)", 0.0, episodes=2)
    out = tmp_path / "x.safetensors"
    outcome = rc.fix_agent(actor, [req], out, env_id=ENV, say=lambda _: None)
    assert outcome.status == "already robust" and not out.exists()
    with pytest.raises(UsageError, match="records no env"):
        rc.fix_agent(actor, [req], out, say=lambda _: None)


def test_a_fix_finds_the_training_data_from_another_directory(tmp_path, monkeypatch, capsys):
    """train records the dataset as given (relative to where it ran) and where it was;
    a fix run from elsewhere takes that data instead of regenerating it."""
    from robustcheck.data.collect import collect
    from robustcheck.data.dataset import save_dataset

    monkeypatch.chdir(tmp_path)
    save_dataset("d", collect(ENV, 4, seed=0), ENV, recipe={"env_id": ENV})
    assert main(["train", "--env", ENV, "--algo", "ddpg", "--dataset", "d", "--out",
                 "a.safetensors", "--epochs", "1", "--cycles", "1", "--batches", "2",
                 "--batch-size", "32", "--eval-episodes", "1"]) == 0  # fmt: skip
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path / "elsewhere")
    data = fine_tuning_data(agents.load(tmp_path / "a.safetensors"), ENV, say=lambda _: None)
    assert data.origin == "recorded" and data.path.resolve() == (tmp_path / "d").resolve()


def test_a_fix_of_an_agent_that_never_succeeds_says_so(tmp_path):
    """As scan does: an untrained torch actor (clean return 0) is hardened, but the fix
    says first that there is nothing there for an attack to take away, and names where
    the agent came from rather than "trained by None"."""
    from robustcheck.fix import FixConfig

    torch.manual_seed(0)
    net = nn.Sequential(nn.Linear(13, 16), nn.ReLU(), nn.Linear(16, 4), nn.Tanh())
    said: list[str] = []
    cfg = FixConfig(budget=1, cycles=1, batches=2, batch_size=32)
    rc.fix_agent(agents.from_torch(net, 10, 3), [Requirement("uniform(eps=0.01)", 1.0,
                 episodes=2)], tmp_path / "x.safetensors", cfg, env_id=ENV, rollouts=4,
                 workers=1, say=said.append)  # fmt: skip
    text = "\n".join(said)
    assert "no clean episode succeeded: Sequential does not solve FetchReach-v4: hardening" in text
    assert "was trained outside robustcheck (a plain torch actor)" in text and "None" not in text


def test_threat_statistics_round_trip_through_a_checkpoint(tmp_path):
    net = nn.Sequential(nn.Linear(13, 16), nn.ReLU(), nn.Linear(16, 4))
    agent = agents.to_mlp(agents.from_torch(net, obs_dim=10, goal_dim=3))
    assert InputStats.own(agent) is None  # no normaliser: ε needs statistics from elsewhere
    stats = InputStats(torch.arange(10.0), torch.full((10,), 0.5), torch.zeros(3),
                       torch.full((3,), 2.0), "clean rollouts of x")  # fmt: skip
    agent.set_threat_stats(stats, stats.source)
    path = agents.save(agent, tmp_path / "a.safetensors", env_id=ENV)
    back = InputStats.own(agents.load(path).agent)
    assert back is not None and back.source == "clean rollouts of x"
    assert torch.equal(back.s_mean, stats.s_mean) and torch.equal(back.g_std, stats.g_std)
    with pytest.raises(UsageError, match="shape"):
        agent.set_threat_stats(InputStats(*(torch.zeros(2),) * 4, "bad"), "bad")


def test_rollout_data_is_collected_once_into_the_cache(tmp_path):
    net = nn.Sequential(nn.Linear(13, 16), nn.ReLU(), nn.Linear(16, 4), nn.Tanh())
    actor = rc.LoadedAgent(agents.from_torch(net, obs_dim=10, goal_dim=3), {"name": "mine"})
    said: list[str] = []
    first = fine_tuning_data(actor, ENV, rollouts=3, seed=1, say=said.append)
    assert first.origin == "rollouts" and first.path.exists() and "collecting 3" in said[-1]
    again = fine_tuning_data(actor, ENV, rollouts=3, seed=1, say=said.append)
    assert again.path == first.path and "reusing" in said[-1]
    other = fine_tuning_data(actor, ENV, rollouts=3, seed=2, say=said.append)
    assert other.path != first.path  # another seed is other data
    with torch.no_grad():
        net[0].weight.add_(1.0)
    moved = fine_tuning_data(actor, ENV, rollouts=3, seed=1, say=said.append)
    assert moved.path != first.path  # other weights are another policy's rollouts


def _record(agent, attack, min_return, **extra):
    return {"agent": agent, "env_id": ENV, "attack": attack, "seeds": [0], "episodes": 3,
            "min_return": min_return, "passed": False, **extra}  # fmt: skip


def test_a_recorded_file_that_is_gone_is_named_unless_the_name_still_loads(capsys, tmp_path):
    zoo_file = str(rc.Zoo.discover().resolve("FetchReach-v4/ddpg")[0])
    recs = [_record("mine", SCR, 20.0, agent_path=str(tmp_path / "moved.safetensors")),
            # another machine's path to a zoo agent: its name loads here
            _record("FetchReach-v4/ddpg", "uniform(eps=0.01)", 10.0,
                    agent_path="/elsewhere/" + Path(zoo_file).name)]  # fmt: skip
    report = tmp_path / "r.json"
    report.write_text(json.dumps({"version": 1, "evaluations": recs}))
    code, _, err = run(capsys, "fix", "--from-report", report, "--out-dir", tmp_path / "h",
                       "--json", tmp_path / "f.json")  # fmt: skip
    assert "Traceback" not in err
    doc = {f["agent"]: f for f in json.loads((tmp_path / "f.json").read_text())["fixes"]}
    assert code == 1 and "moved.safetensors, the file the report recorded for mine" in (
        doc["mine"]["error"])  # fmt: skip
    assert doc["FetchReach-v4/ddpg"]["status"] == "already robust"


def test_a_mixed_report_fixes_what_it_can_and_names_what_it_cannot(capsys, tmp_path):
    changed = tmp_path / "a.safetensors"
    changed.write_bytes(rc.Zoo.discover().resolve("FetchReach-v4/ddpg")[0].read_bytes())
    recs = [
        _record("a", SCR, 20.0, agent_path=str(changed), agent_sha256="0" * 64),
        _record("nobody/else", SCR, 20.0),
        _record("FetchReach-v4/ddpg", "uniform(eps=0.01)", 10.0),  # holds on re-evaluation
    ]
    report = tmp_path / "r.json"
    report.write_text(json.dumps({"version": 1, "evaluations": recs}))
    out_dir = tmp_path / "hardened"
    code, out, err = run(capsys, "fix", "--from-report", report, "--out-dir", out_dir,
                         "--json", tmp_path / "f.json")  # fmt: skip
    assert code == 1, err
    doc = json.loads((tmp_path / "f.json").read_text())
    status = {f["agent"]: (f["status"], f["error"]) for f in doc["fixes"]}
    assert status["FetchReach-v4/ddpg"] == ("already robust", None)
    assert status["a"][0] == "cannot fix" and "has changed since" in status["a"][1]
    assert status["nobody/else"][0] == "cannot fix" and "nobody/else" in status["nobody/else"][1]
    assert not out_dir.exists()  # nothing written, not even an empty directory
    assert "cannot fix" in out + err
    # the example CI workflow's layout: the JSON inside --out-dir, which is kept for it
    code, out, err = run(capsys, "fix", "--from-report", report, "--out-dir", out_dir,
                         "--json", out_dir / "fix.json")  # fmt: skip
    assert code == 1 and "Traceback" not in err, err
    assert [p.name for p in out_dir.iterdir()] == ["fix.json"]
    assert len(json.loads((out_dir / "fix.json").read_text())["fixes"]) == 3


@pytest.mark.slow
def test_a_report_with_an_sb3_agent_hardens_and_exports_it(capsys, tmp_path, sb3_zip, monkeypatch):
    """An SB3 agent of a report is hardened and exported, also where matplotlib is not
    installed (the sb3 extra does not bring it): the PNGs alone are left out, said once,
    and the summary and the exit code are the run's."""
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # (import fails, as uninstalled)
    changed = tmp_path / "a.safetensors"
    changed.write_bytes(rc.Zoo.discover().resolve("FetchReach-v4/ddpg")[0].read_bytes())
    recs = [
        _record("sac", SCR, 25.0, agent_path=str(sb3_zip), agent_sha256=file_sha256(sb3_zip)),
        _record("a", SCR, 20.0, agent_path=str(changed), agent_sha256="0" * 64),
    ]
    report = tmp_path / "r.json"
    report.write_text(json.dumps({"version": 1, "evaluations": recs}))
    out_dir = tmp_path / "hardened"
    code, out, err = run(capsys, "fix", "--from-report", report, "--out-dir", out_dir,
                       *TINY[:-2], "--export", "sb3")  # fmt: skip
    assert code == 1, err[-2000:]  # one agent could not be fixed
    written = sorted(p.name for p in out_dir.iterdir())
    assert "sac.hardened.safetensors" in written and "sac.hardened.zip" in written
    assert not any(n.startswith("a.") for n in written) and not any(".png" in n for n in written)
    assert err.count("no per-agent plots") == 1 and "robustcheck fix --from-report" in out


@pytest.mark.slow
def test_fix_from_report_on_a_local_ray_equals_the_serial_run(capsys, tmp_path, sb3_zip):
    """Two agents of a report fixed as two Ray tasks: the same outcomes and bit-identical
    hardened weights as the serial run; a problem agent is still reported."""
    pytest.importorskip("ray")
    other = tmp_path / "sac2.zip"
    shutil.copyfile(sb3_zip, other)
    changed = tmp_path / "a.safetensors"
    changed.write_bytes(rc.Zoo.discover().resolve("FetchReach-v4/ddpg")[0].read_bytes())
    recs = [
        _record("sac", SCR, 25.0, agent_path=str(sb3_zip), agent_sha256=file_sha256(sb3_zip)),
        _record("sac2", SCR, 25.0, agent_path=str(other), agent_sha256=file_sha256(other)),
        _record("a", SCR, 20.0, agent_path=str(changed), agent_sha256="0" * 64),
    ]
    report = tmp_path / "r.json"
    report.write_text(json.dumps({"version": 1, "evaluations": recs}))
    runs = {}
    for how, extra in (("serial", []), ("ray", ["--ray"])):
        out_dir = tmp_path / how
        code, _, err = run(capsys, "fix", "--from-report", report, "--out-dir", out_dir,
                           *TINY, "--json", tmp_path / f"{how}.json", *extra)  # fmt: skip
        assert code == 1, err[-2000:]  # the changed agent cannot be fixed
        runs[how] = json.loads((tmp_path / f"{how}.json").read_text())["fixes"]
    for a, b in zip(runs["serial"], runs["ray"], strict=True):
        assert (a["agent"], a["status"], a["after"]) == (b["agent"], b["status"], b["after"])
    for name in ("sac", "sac2"):
        w1 = load_tensors(tmp_path / "serial" / f"{name}.hardened.safetensors")[0]
        w2 = load_tensors(tmp_path / "ray" / f"{name}.hardened.safetensors")[0]
        assert w1.keys() == w2.keys() and all(torch.equal(w1[k], w2[k]) for k in w1)
    code, _, err = run(capsys, "fix", "FetchReach-v4/ddpg", "--attack", SCR, "--min-return",
                       "25", "--out", tmp_path / "x.safetensors", "--ray")  # fmt: skip
    assert code == 2 and "--from-report" in err
    from robustcheck.distributed import run_tasks  # tasks larger than any node: refused

    with pytest.raises(UsageError, match="largest node of the Ray cluster has"):
        run_tasks(abs, [(-1,)], "", num_cpus=4096)
