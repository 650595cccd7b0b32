"""Every surface takes every agent: ``robustcheck import``, ``scan``, ``zoo add``, the
plugin, ``rc.evaluate`` and ``rc.robustness_radius`` on a stable-baselines3 zip made by
the test itself (random weights, the real FetchReach env), and the import's refusals."""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

import robustcheck as rc
from robustcheck import agents
from robustcheck.api import resolve_agent
from robustcheck.cli import main
from robustcheck.envs import import_gym
from robustcheck.errors import UsageError
from robustcheck.zoo import Zoo, read_manifest

pytest_plugins = ["pytester"]

ENV = "FetchReach-v4"


def _sha(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def sb3(tmp_path_factory, make_sb3_zips) -> dict[str, Any]:
    """A SAC model zip, a TD3 model zip and a VecNormalize file of FetchReach."""
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    tmp = tmp_path_factory.mktemp("import")
    out: dict[str, Any] = dict(make_sb3_zips(tmp, [32, 32], seed=7))
    venv = VecNormalize(DummyVecEnv([lambda: import_gym().make(ENV)]))
    venv.seed(0)
    venv.action_space.seed(0)
    venv.reset()
    for _ in range(150):
        venv.step(np.array([venv.action_space.sample()]))
    venv.save(str(tmp / "vecnormalize.pkl"))
    out["venv"] = (venv, tmp / "vecnormalize.pkl")
    return out


def run(capsys, *argv: Any) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _obs(n: int = 32) -> dict[str, np.ndarray]:
    env = import_gym().make(ENV)
    env.action_space.seed(1)
    obs, _ = env.reset(seed=1)
    out = []
    for t in range(n):
        if t % 8 == 0:
            obs, _ = env.reset(seed=1 + t)
        out.append(obs)
        obs, *_ = env.step(env.action_space.sample())
    return {k: np.stack([o[k] for o in out]) for k in out[0]}


# -- robustcheck import ----------------------------------------------------------------------


def test_import_converts_and_prints_what_it_read(sb3, tmp_path, capsys):
    model, zip_path = sb3["sac"]
    venv, vn = sb3["venv"]
    out = tmp_path / "agent.safetensors"
    code, text, err = run(
        capsys, "import", zip_path, "--env", ENV, "--vecnormalize", vn, "--out", out
    )
    assert code == 0, err
    for line in (
        "algorithm:",
        "sac",
        "actor:",
        "16→32→32→4",
        "critics:",
        "2 × 20→32→32→1",
        "stats source:",
        "VecNormalize file vecnormalize.pkl (sha256",
        "stable-baselines3:",
        f"wrote:             {out}",
    ):
        assert line in text
    la = agents.load(out)
    obs = _obs()
    want, _ = model.predict(venv.normalize_obs(obs), deterministic=True)
    s, g = torch.as_tensor(obs["observation"]), torch.as_tensor(obs["desired_goal"])
    np.testing.assert_allclose(la.agent.act(s, g).detach().numpy(), want, atol=1e-5, rtol=0)
    assert la.meta["source"]["sha256"] == _sha(zip_path)
    assert la.meta["command"].startswith("robustcheck import ")

    before = out.read_bytes()
    code, _, err = run(capsys, "import", zip_path, "--env", ENV, "--out", out)
    assert code == 2 and "already exists" in err and "--overwrite" in err
    assert len(err.strip().splitlines()) == 1 and out.read_bytes() == before
    code, _, err = run(capsys, "import", zip_path, "--env", ENV, "--out", out, "--overwrite")
    assert code == 0 and out.read_bytes() != before  # now without the VecNormalize
    assert agents.load(out).agent.stats_source is None


def _mark(path: str) -> None:  # pragma: no cover - must never run
    Path(path).write_text("executed")


class _Payload:
    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (_mark, (self.marker,))


def _zip(path: Path, entries: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for name, raw in entries.items():
            z.writestr(name, raw)
    return path


def test_import_refuses_bad_input_with_one_line_and_writes_nothing(
    sb3, tmp_path, capsys, monkeypatch
):
    marker = tmp_path / "marker"
    buf = io.BytesIO()
    torch.save({"actor.mu.0.weight": _Payload(marker)}, buf)
    evil = _zip(tmp_path / "evil.zip", {"policy.pth": buf.getvalue(), "data": b"{}"})
    no_policy = _zip(tmp_path / "nopolicy.zip", {"data": b"{}"})
    bomb = _zip(tmp_path / "bomb.zip", {"policy.pth": b"\0" * (3 << 20)})
    monkeypatch.setattr(agents.sb3, "MAX_ENTRY_BYTES", 1 << 20)
    bad_vn = tmp_path / "bad.pkl"
    bad_vn.write_bytes(b"\x80\x04" + b"\xff" * 64)
    _, good = sb3["sac"]
    out = tmp_path / "out" / "a.safetensors"
    out.parent.mkdir()
    cases = [
        ([evil], "not a plain weights file"),
        ([no_policy], "has no policy.pth"),
        ([bomb], "zip bomb"),
        ([good, "--vecnormalize", bad_vn], "is not a readable pickle"),
        ([good, "--vecnormalize", tmp_path / "none.pkl"], "does not exist"),
        ([tmp_path / "absent.zip"], "does not exist"),
        ([good, "--algo", "td3"], "weights are those of a SAC/TQC policy"),
    ]
    for args, message in cases:
        code, text, err = run(capsys, "import", args[0], "--env", ENV, *args[1:], "--out", out)
        assert code == 2, (args, err)
        assert message in err, (message, err)
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
        assert not text
    assert not list(out.parent.iterdir()) and not marker.exists()
    # the output is checked before the input is read
    code, _, err = run(capsys, "import", evil, "--env", ENV, "--out", tmp_path / "no/a.safetensors")
    assert code == 2 and "directory" in err and "does not exist" in err
    code, _, err = run(capsys, "import", good, "--env", ENV, "--out", tmp_path / "a.pt")
    assert code == 2 and ".safetensors" in err
    code, _, err = run(capsys, "import", good, "--env", "FetchReach-v9", "--out", out)
    assert code == 2 and "unknown env id" in err


def _saved(directory: Path, name: str, cls: Any, seed: int = 5, **kwargs: Any) -> tuple[Any, Path]:
    """An SB3 ``MultiInputPolicy`` model of FetchReach with ``kwargs``, its weights moved
    as ``make_sb3_zips`` moves them (so a wrong activation shows in the actions), saved."""
    model = cls("MultiInputPolicy", import_gym().make(ENV), device="cpu", seed=0, **kwargs)
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in model.policy.parameters():
            p.add_(0.3 * torch.randn(p.shape, generator=gen))
    model.save(directory / f"{name}.zip")
    return model, directory / f"{name}.zip"


class _MyActivation(torch.nn.SiLU):  # a user's class: it may compute anything
    pass


@pytest.mark.parametrize(
    ("algo", "activation"),
    [("sac", torch.nn.ELU), ("td3", torch.nn.LeakyReLU), ("sac", torch.nn.GELU)],
)
def test_import_takes_every_activation_the_checkpoint_records(algo, activation, tmp_path, capsys):
    sb3 = pytest.importorskip("stable_baselines3")
    cls = {"sac": sb3.SAC, "td3": sb3.TD3}[algo]
    kwargs = {"net_arch": [32, 32], "activation_fn": activation}
    model, zip_path = _saved(tmp_path, algo, cls, policy_kwargs=kwargs, buffer_size=100)
    out = tmp_path / "agent.safetensors"
    code, text, err = run(capsys, "import", zip_path, "--env", ENV, "--out", out)
    assert code == 0, err
    assert f"({activation.__name__}; output tanh)" in text
    obs = _obs()
    want, _ = model.predict(obs, deterministic=True)
    s, g = torch.as_tensor(obs["observation"]), torch.as_tensor(obs["desired_goal"])
    got = agents.load(out).agent.act(s, g).detach().numpy()  # (through the checkpoint)
    np.testing.assert_allclose(got, want, atol=1e-6, rtol=0)


def test_import_refuses_an_activation_of_the_users_own(tmp_path, capsys):
    sb3 = pytest.importorskip("stable_baselines3")
    kwargs = {"net_arch": [8], "activation_fn": _MyActivation}
    _, zip_path = _saved(tmp_path, "mine", sb3.SAC, policy_kwargs=kwargs, buffer_size=100)
    out = tmp_path / "agent.safetensors"
    code, _, err = run(capsys, "import", zip_path, "--env", ENV, "--out", out)
    assert code == 2 and "_MyActivation" in err and "from_torch" in err, err
    assert len(err.strip().splitlines()) == 1 and not out.exists()


def test_a_zip_of_another_algorithm_is_refused_by_its_name(sb3, tmp_path, capsys, monkeypatch):
    import pickle

    import cloudpickle
    from stable_baselines3 import A2C, PPO

    ppo = _saved(tmp_path, "ppo", PPO, n_steps=64, batch_size=32)[1]
    a2c = _saved(tmp_path, "a2c", A2C)[1]
    sac = agents.from_sb3(sb3["sac"][1], ENV)

    def unpickled(*_: Any, **__: Any) -> None:  # pragma: no cover - must never run
        raise AssertionError("unpickled")

    # the name comes from the zip's JSON: SB3's own loading (cloudpickle) is never used
    monkeypatch.setattr(cloudpickle, "loads", unpickled)
    monkeypatch.setattr(pickle, "loads", unpickled)
    out = tmp_path / "agent.safetensors"
    for path, message in (
        (ppo, f"{ppo} is a PPO model (on-policy): robustcheck imports TD3, DDPG, SAC and TQC"),
        (a2c, f"{a2c} is an A2C model (on-policy)"),
    ):
        code, text, err = run(capsys, "import", path, "--env", ENV, "--out", out)
        assert code == 2 and message in err, err
        assert len(err.strip().splitlines()) == 1 and "actor.mu" not in err and not text
        code, text, err = run(capsys, "scan", path, "--env", ENV, "--episodes", 1)
        assert code == 2 and message in err and not text, err
    assert not out.exists()
    with pytest.raises(UsageError, match="is a PPO model"):
        agents.from_sb3(ppo, ENV, "sac")  # whatever algo= says
    with pytest.raises(UsageError, match="is a PPO model"):
        agents.export_sb3(ppo, sac, tmp_path / "x.zip")
    assert not (tmp_path / "x.zip").exists()


def test_export_counts_what_it_changed_and_fix_names_the_vecnormalize_file(
    sb3, tmp_path, capsys, monkeypatch
):
    from robustcheck.agents.export import describe_export
    from robustcheck.cli import fix as fix_cli
    from robustcheck.fix import FixOutcome

    _, zip_path = sb3["sac"]
    agent = agents.from_sb3(zip_path, ENV)
    with torch.no_grad():  # every actor and critic weight moves, as a fine-tuning's do
        for p in [*agent.actor.parameters(), *agent.critics.parameters()]:
            p.add_(0.01)
    exported = tmp_path / "h.zip"
    summary = agents.export_sb3(zip_path, agent, exported)
    before = torch.load(io.BytesIO(zipfile.ZipFile(zip_path).read("policy.pth")),
                        weights_only=True)  # fmt: skip
    after = torch.load(io.BytesIO(zipfile.ZipFile(exported).read("policy.pth")), weights_only=True)
    changed = [k for k in before if not torch.equal(before[k], after[k])]
    online = [k for k in changed if k.startswith(("actor.", "critic."))]
    targets = [k for k in changed if k.startswith("critic_target.")]
    assert len(changed) == len(online) + len(targets) == 30  # (SAC: no actor target)
    n_actor = sum(k.startswith("actor.") for k in online)
    entries = len(zipfile.ZipFile(zip_path).namelist()) - 1
    assert describe_export(summary) == (
        f"{n_actor} actor and {len(online) - n_actor} critic tensors replaced, "
        f"{len(targets)} target-network tensors set to them, {entries} other entries copied "
        "byte for byte"
    )

    # the CLI's last word on the export names the VecNormalize file the zip runs with
    vn = sb3["venv"][1]
    out = tmp_path / "h.safetensors"
    done = FixOutcome("sac", ENV, "fixed", [], out=str(out), exported=str(exported))
    monkeypatch.setattr(fix_cli, "fix_agent", lambda *a, **kw: done)
    argv = ["fix", zip_path, "--env", ENV, "--attack", "uniform(eps=0.1)", "--min-return", 1,
            "--export", "sb3", "--out", out]  # fmt: skip
    code, text, err = run(capsys, *argv, "--vecnormalize", vn)
    said = "".join((text + err).split())  # (the console wraps long paths anywhere)
    assert code == 0 and f"wrote{exported}(stable-baselines3:SAC.load/TD3.loadit" in said
    assert f"VecNormalize.load('{vn}',venv)" in said and "unchanged" in said
    code, text, err = run(capsys, *argv)
    assert code == 0 and "VecNormalize" not in text + err


# -- scan, evaluate, radius ------------------------------------------------------------------


@pytest.mark.slow
def test_scan_of_a_zip_equals_scan_of_its_import(sb3, tmp_path, capsys):
    _, zip_path = sb3["td3"]
    ckpt = tmp_path / "td3.safetensors"
    assert run(capsys, "import", zip_path, "--env", ENV, "--out", ckpt)[0] == 0
    docs = []
    for ref, extra in ((zip_path, ["--env", ENV]), (ckpt, [])):
        path = tmp_path / f"{Path(ref).suffix[1:]}.json"
        code, _, err = run(capsys, "scan", ref, *extra, "--episodes", 2, "--json", path)
        assert code == 0, err
        docs.append(json.loads(path.read_text()))
    a, b = docs
    assert a["agent_sha256"] == _sha(zip_path) and b["agent_sha256"] == _sha(ckpt)
    assert a["stats_source"] == b["stats_source"]

    def numbers(result: dict[str, Any]) -> dict[str, Any]:
        return {
            k: v for k, v in result.items() if k not in ("wall_s", "agent_sha256", "agent_path")
        }

    assert numbers(a["clean"]) == numbers(b["clean"])
    rows_a, rows_b = a["attacks"]["0.1"], b["attacks"]["0.1"]
    assert len(rows_a) == len(rows_b) == 9  # the paper's set, SA attacks included (a critic)
    for ra, rb in zip(rows_a, rows_b, strict=True):
        assert numbers(ra) == numbers(rb)
    assert len({tuple(r["final_distance"][0]) for r in rows_a}) > 1  # the attacks differ
    code, _, err = run(capsys, "scan", zip_path, "--episodes", 1)
    assert code == 2 and "give the env id" in err and len(err.strip().splitlines()) == 1


def test_one_vecnormalize_file_is_refused_for_several_agents(sb3, tmp_path, capsys):
    (_, a), (_, b) = sb3["sac"], sb3["td3"]
    out = tmp_path / "scan.json"
    code, text, err = run(capsys, "scan", a, b, "--env", ENV, "--vecnormalize", sb3["venv"][1],
                          "--episodes", 1, "--json", out)  # fmt: skip
    assert code == 2 and "--vecnormalize belongs to one SB3 zip and 2 agents" in err, err
    assert len(err.strip().splitlines()) == 1 and not text and not out.exists()


def test_an_unsolved_zip_without_its_vecnormalize_file_is_told_to_pass_one(sb3, capsys):
    _, zip_path = sb3["td3"]
    args = ["scan", zip_path, "--env", ENV, "--attack", "uniform(eps=0.1)", "--episodes", 1]
    hint = "if it was trained behind VecNormalize, pass --vecnormalize FILE"
    code, _, err = run(capsys, *args)
    said = " ".join(err.split())
    assert code == 0 and "No clean episode succeeded" in said and hint in said, err
    code, _, err = run(capsys, *args, "--vecnormalize", sb3["venv"][1])
    said = " ".join(err.split())
    assert code == 0 and "No clean episode succeeded" in said and hint not in said, err


def test_library_faces_take_a_zip(sb3):
    _, zip_path = sb3["sac"]
    r = rc.evaluate(str(zip_path), ENV, "uniform(eps=0.1)", episodes=2)
    direct = rc.evaluate(agents.from_sb3(zip_path, ENV), ENV, "uniform(eps=0.1)", episodes=2)
    assert r.agent_sha256 == direct.agent_sha256 == _sha(zip_path)
    assert r.agent_path == str(zip_path)
    np.testing.assert_array_equal(r.returns, direct.returns)
    radius = rc.robustness_radius(
        zip_path, ENV, "uniform", min_return=0.0, hi=0.05, episodes=1, tol=0.05
    )
    assert radius.status == "above_range"  # min_return 0 always holds
    loaded = resolve_agent(zip_path, env_id=ENV, vecnormalize=sb3["venv"][1])
    assert loaded.meta["vecnormalize"]["sha256"] == _sha(sb3["venv"][1])
    assert resolve_agent(loaded) is loaded
    with pytest.raises(UsageError, match="stable-baselines3 zip: give the env id"):
        resolve_agent(zip_path)
    with pytest.raises(UsageError, match="zips only"):
        resolve_agent("FetchReach-v4/ddpg", vecnormalize=sb3["venv"][1])


# -- zoo add ---------------------------------------------------------------------------------


def test_zoo_add_converts_a_zip_beside_it(sb3, tmp_path, capsys):
    zoo_dir = tmp_path / "zoo"
    (zoo_dir / "sb3").mkdir(parents=True)
    zip_path = zoo_dir / "sb3" / "sac.zip"
    zip_path.write_bytes(sb3["sac"][1].read_bytes())
    argv = ["zoo", "add", "mine/sac", zip_path, "--zoo", zoo_dir, "--seeds", "0"]
    code, _, err = run(capsys, *argv, "--episodes", 1)
    assert code == 2 and "pass --env" in err and not (zoo_dir / "sb3" / "sac.safetensors").exists()
    code, _, err = run(capsys, *argv, "--episodes", 1, "--env", ENV)
    assert code == 0, err
    assert "converted sb3/sac.zip to sb3/sac.safetensors" in err
    entry = read_manifest(zoo_dir)["mine/sac"]
    assert entry["file"] == "sb3/sac.safetensors" and entry["algo"] == "sac"
    assert entry["converted_from"] == {
        "file": "sb3/sac.zip",
        "sha256": _sha(zip_path),
        "vecnormalize": None,
    }
    assert entry["train_command"].startswith("robustcheck import sb3/sac.zip --env FetchReach-v4")
    assert Zoo(zoo_dir).load("mine/sac").sha256 == entry["sha256"]
    # again: the conversion is reused; a different checkpoint in its place is refused
    assert run(capsys, *argv, "--episodes", 1, "--env", ENV)[0] == 0
    other = agents.from_torch(torch.nn.Sequential(torch.nn.Linear(13, 8), torch.nn.ReLU(),
                                                  torch.nn.Linear(8, 4)), 10, 3)  # fmt: skip
    agents.save(other, zoo_dir / "sb3" / "sac.safetensors", ENV, overwrite=True)
    code, _, err = run(capsys, *argv, "--episodes", 1, "--env", ENV)
    assert code == 2 and "is not the conversion of sb3/sac.zip" in err


# -- the pytest plugin -----------------------------------------------------------------------


def test_plugin_records_path_and_sha256_of_a_zip_agent(sb3, pytester):
    _, zip_path = sb3["td3"]
    pytester.makepyfile(
        test_zip=f"""
import robustcheck as rc

ZIP = {str(zip_path)!r}

def test_fixture(robustness):
    robustness.evaluate(ZIP, "FetchReach-v4", "uniform(eps=0.05)")

def test_factory(gcrl_agent, robustness):
    agent = gcrl_agent(ZIP, env_id="FetchReach-v4")
    assert gcrl_agent(ZIP, env_id="FetchReach-v4") is agent
    assert agent.sha256 and agent.path == ZIP
    robustness.evaluate(agent, None, "uniform(eps=0.05)")

def test_object(robustness):
    robustness.evaluate(rc.agents.from_sb3(ZIP, "FetchReach-v4"), "FetchReach-v4")
"""
    )
    report = pytester.path / "report.json"
    result = pytester.runpytest(
        "-p", "no:xdist", "--robustcheck-episodes", "1", f"--robustcheck-report={report}"
    )
    result.assert_outcomes(passed=3)
    records = json.loads(report.read_text())["evaluations"]
    assert len(records) == 3
    for r in records:
        assert r["agent_path"] == str(zip_path)
        assert r["agent_sha256"] == _sha(zip_path)
        assert r["agent"] == "td3"


def test_a_report_of_a_zip_behind_vecnormalize_fixes_it_with_that_file(
    sb3, pytester, monkeypatch, capsys
):
    """The VecNormalize file is part of an SB3 agent: the report records it (path and
    sha256) and ``fix --from-report`` loads the zip with it, not the zip alone (which
    measured another agent: the input without its normalisation)."""
    import shutil

    from robustcheck.cli import fix as fix_cli

    _, zip_path = sb3["td3"]
    vn = pytester.path / "vn.pkl"
    shutil.copy(sb3["venv"][1], vn)
    pytester.makepyfile(
        test_vn=f"""
def test_vn(gcrl_agent, robustness):
    agent = gcrl_agent({str(zip_path)!r}, env_id="FetchReach-v4", vecnormalize={str(vn)!r})
    robustness.assert_robust(agent, None, "uniform(eps=0.05)", max_drop=0.0, min_return=31)
"""
    )
    report = pytester.path / "report.json"
    result = pytester.runpytest(
        "-p", "no:xdist", "--robustcheck-episodes", "1", f"--robustcheck-report={report}"
    )
    result.assert_outcomes(failed=1)
    (rec,) = json.loads(report.read_text())["evaluations"]
    assert rec["vecnormalize"] == {"path": str(vn), "sha256": _sha(vn)}
    assert rec["min_return"] == 31  # the stricter of min_return and max_drop's threshold

    seen = []
    monkeypatch.setattr(fix_cli, "_one", lambda *a, **kw: seen.append(a) or (_ for _ in ()).throw(
        UsageError("stop here")))  # fmt: skip
    assert main(["fix", "--from-report", str(report), "--out-dir", str(pytester.path / "h")]) == 1
    assert seen[0][0] == str(zip_path) and seen[0][-1] == str(vn)  # the zip, with its file
    code = main(["fix", "--from-report", str(report), "--vecnormalize", str(vn)])
    assert code == 2 and "drop --vecnormalize" in capsys.readouterr().err
    vn.write_bytes(vn.read_bytes() + b"\0")  # changed since the report: not fixed blindly
    seen.clear()
    assert main(["fix", "--from-report", str(report), "--out-dir", str(pytester.path / "h")]) == 1
    assert not seen and "(VecNormalize) has changed since the report" in capsys.readouterr().out


def test_scan_critic_from_a_zip_takes_its_vecnormalize_file(sb3, tmp_path, capsys):
    """A transfer attack through an SB3 critic trained behind VecNormalize: the zip's
    statistics come with it (--critic-vecnormalize), and are refused without the zip."""
    _, zip_path = sb3["sac"]
    _, vn = sb3["venv"]
    spec = ["--attack", "sa-pgd(eps=0.1)", "--episodes", 1]
    reports = {}
    for extra in ([], ["--critic-vecnormalize", vn]):
        out = tmp_path / f"scan{len(extra)}.json"
        code, _, err = run(capsys, "scan", "FetchReach-v4/ddpg", "--critic-from", zip_path,
                           *extra, *spec, "--json", out)  # fmt: skip
        assert code == 0, err
        reports[len(extra)] = json.loads(out.read_text())
    critics = [r["critic"] for d in reports.values() for r in d["attacks"]["0.1"]]
    assert (
        critics[0]
        == "critic of sac (SB3 critic qf0 (of 2); its inputs not normalised), transferred"
    )
    with_file = "critic of sac (SB3 critic qf0 (of 2); its inputs normalised with VecNormalize"
    assert critics[1].startswith(with_file + " file vecnormalize.pkl (sha256 "), critics
    code, _, err = run(capsys, "scan", "FetchReach-v4/ddpg", "--critic-vecnormalize", vn, *spec)
    assert code == 2 and "give --critic-from ZIP" in err and len(err.strip().splitlines()) == 1
    code, _, err = run(capsys, "scan", "FetchReach-v4/ddpg", "--critic-from",
                       "FetchReach-v4/gcsl", "--critic-vecnormalize", vn, *spec)  # fmt: skip
    assert code == 2 and "--critic-from FetchReach-v4/gcsl is not one" in err, err
