"""Any Gymnasium goal env: PointMaze, AntMaze, HandReach, the dense Fetch variants, env
kwargs, factories and env objects, episodes the env ends early, and the metric defined
through the env's own reward (real MuJoCo, small budgets)."""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

import robustcheck as rc
from robustcheck import seeding
from robustcheck.agent import GCAgent
from robustcheck.attacks import KINDS
from robustcheck.data.collect import collect
from robustcheck.envs import GAMMA, goal_task, import_gym, max_return, rollout
from robustcheck.errors import UsageError

POINTMAZE = "PointMaze_UMaze-v3"
CORRIDOR = {"maze_map": [[1, 1, 1, 1, 1, 1], [1, 0, 0, 0, 0, 1], [1, 1, 1, 1, 1, 1]]}
"""A straight 4-cell corridor: the controller below reaches every goal in it."""


def controller(kp: float = 5.0, kd: float = 1.0) -> nn.Sequential:
    """A PD controller toward the goal as a torch MLP on ``concat(s, g)`` (PointMaze:
    ``s = [x, y, vx, vy]``, ``g = [gx, gy]``): ``tanh(kp·(g − x) − kd·v)``, written
    exactly through a ReLU layer (``x = ReLU(x) − ReLU(−x)``)."""
    gain = torch.tensor([[-kp, 0, -kd, 0, kp, 0], [0, -kp, 0, -kd, 0, kp]], dtype=torch.float32)
    net = nn.Sequential(nn.Linear(6, 12), nn.ReLU(), nn.Linear(12, 2), nn.Tanh())
    with torch.no_grad():
        eye = torch.eye(6)
        net[0].weight.copy_(torch.cat([eye, -eye]))
        net[0].bias.zero_()
        net[2].weight.copy_(torch.cat([gain, -gain], 1))
        net[2].bias.zero_()
    return net


@pytest.fixture(scope="module")
def maze_agent():
    """The controller as a robustcheck MLP agent, with a (random) critic for SA attacks."""
    torch.manual_seed(0)
    critic = nn.Sequential(nn.Linear(8, 16), nn.ReLU(), nn.Linear(16, 1))
    agent = rc.agents.from_torch(controller(), 4, 2, 2, critic=critic)
    agent.meta["name"] = "pd-controller"
    return agent


@pytest.fixture(scope="module")
def reach_agent_zoo():
    return rc.load_agent("FetchReach-v4/ddpg")


def fitted_agent(env_id: str, seed: int = 0) -> GCAgent:
    """A random-weight GCAgent whose normaliser is fitted on two random episodes."""
    task = goal_task(env_id)
    eps = collect(env_id, 2, seed=seed)
    torch.manual_seed(seed)
    agent = GCAgent(task.obs_dim, task.goal_dim, task.action_dim)
    s, g = eps.states_and_goals()
    agent.fit_normalizer(torch.as_tensor(s, dtype=torch.float32),
                         torch.as_tensor(g, dtype=torch.float32))  # fmt: skip
    return agent.eval()


@pytest.mark.parametrize(
    "env_id, horizon, key, ag_start, reached, dense",
    [
        (POINTMAZE, 300, "success", 0, 1.0, False),
        ("AntMaze_UMaze-v5", 700, "success", None, 1.0, False),
        ("HandReach-v3", 50, "is_success", 48, 0.0, False),
        ("FetchReachDense-v4", 50, "is_success", 0, 0.0, True),
    ],
)
def test_the_task_reads_horizon_success_and_reward_from_the_env(
    env_id, horizon, key, ag_start, reached, dense
):
    task = goal_task(env_id)
    assert (task.horizon, task.success_key, task.achieved_goal_start) == (horizon, key, ag_start)
    assert task.reached_reward == reached and task.dense is dense
    assert ("dense" in task.reward_note) is dense
    assert task.max_return == pytest.approx((1 - GAMMA**horizon) / (1 - GAMMA))
    g = np.zeros((1, task.goal_dim))
    assert task.success(g, g).tolist() == [1.0]
    assert task.success(g + 10.0, g).tolist() == [0.0]


def test_max_return_is_per_horizon():
    assert max_return(50) == pytest.approx(rc.MAX_RETURN)
    assert max_return(300) == pytest.approx(49.88, abs=0.01)


def _act(agent):
    def act(t, s, g, slots):
        with torch.no_grad():
            return agent.act(torch.as_tensor(s, dtype=torch.float32),
                             torch.as_tensor(g, dtype=torch.float32)).numpy()  # fmt: skip

    return act


def test_success_test_agrees_with_the_envs_own_success_report(maze_agent):
    """On episodes that reach their goals, the metric's success test at the last step is
    the env's own info['success'] (final_success)."""
    task = goal_task(POINTMAZE, CORRIDOR)
    eps = rollout(task, range(6), _act(maze_agent))
    assert eps.final_success.sum() >= 4
    mine = task.success(eps.final_achieved_goal, eps.goal)
    assert np.array_equal(mine, eps.final_success)


def test_episodes_the_env_ends_stop_there_and_earn_nothing_after(maze_agent):
    """continuing_task=False: the maze ends an episode at its goal. The episode stops, its
    return is γ^(steps − 1) (reward 1 on the last step only), the data keeps its length."""
    kwargs = {**CORRIDOR, "continuing_task": False}
    eps = rollout(POINTMAZE, seeding.episode_seeds(0, 6), _act(maze_agent), env_kwargs=kwargs)
    ended = eps.terminated
    assert ended.sum() >= 4 and (eps.steps[ended] < 300).all()
    np.testing.assert_allclose(eps.returns[ended], GAMMA ** (eps.steps[ended] - 1.0))
    assert (eps.final_success[ended] == 1).all()
    r = rc.evaluate(maze_agent, POINTMAZE, None, episodes=6, env_kwargs=kwargs)
    assert r.env_kwargs == kwargs and r.horizon == 300
    assert np.array_equal(r.returns.ravel(), eps.returns)


@pytest.mark.parametrize("env_id", [POINTMAZE, "FetchReachDense-v4"])
@pytest.mark.parametrize("kind", list(KINDS))
def test_every_attack_kind_is_deterministic(env_id, kind, maze_agent, reach_agent_zoo):
    """rc.evaluate with a torch agent on each env under each attack kind: the same numbers
    on a second run, within the metric's range, the reward it used recorded."""
    agent = maze_agent if env_id == POINTMAZE else reach_agent_zoo
    spec = f"{kind}(eps=0.1)" if kind != "none" else "none"
    a = rc.evaluate(agent, env_id, spec, episodes=2, seeds=[0])
    if kind == "worst":  # its members are the other kinds, each checked on its own
        assert len(a.members) == 9 and a.mean == min(m.mean for m in a.members)
    else:
        b = rc.evaluate(agent, env_id, spec, episodes=2, seeds=[0])
        assert np.array_equal(a.returns, b.returns)
        assert np.array_equal(a.final_success, b.final_success)
    assert a.horizon == goal_task(env_id).horizon
    assert 0 <= a.mean <= a.max_return
    assert a.reward == goal_task(env_id).reward_note
    if env_id == "FetchReachDense-v4":
        assert "dense" in a.reward


def test_the_pd_controller_is_a_meaningful_agent_on_pointmaze(maze_agent):
    """Clean it reaches some goals; SCR (ε in the norm space of its clean rollouts) drags
    it off them: the attacks do something on this env."""
    clean = rc.evaluate(maze_agent, POINTMAZE, None, episodes=6)
    attacked = rc.evaluate(maze_agent, POINTMAZE, "scr-pgd(eps=0.5, neg=s-g)", episodes=6)
    assert clean.mean > 5 and attacked.mean < clean.mean - 2
    assert attacked.stats_source.startswith("clean rollouts of the agent")


@pytest.mark.parametrize("env_id", ["HandReach-v3", "AntMaze_UMaze-v5"])
def test_hand_and_ant_evaluate_clean_and_under_scr(env_id):
    agent = fitted_agent(env_id)
    clean = rc.evaluate(agent, env_id, None, episodes=1)
    scr = rc.evaluate(agent, env_id, "scr-pgd(eps=0.1, neg=s-g)", episodes=1)
    again = rc.evaluate(agent, env_id, "scr-pgd(eps=0.1, neg=s-g)", episodes=1)
    assert clean.horizon == scr.horizon == goal_task(env_id).horizon
    assert np.array_equal(scr.returns, again.returns)
    assert scr.stats_source == "own normaliser"


def test_factories_and_env_objects_give_the_ids_numbers(maze_agent):
    gym = import_gym()
    ref = rc.evaluate(maze_agent, POINTMAZE, "uniform(eps=0.1)", episodes=3)
    by_factory = rc.evaluate(
        maze_agent, lambda: gym.make(POINTMAZE), "uniform(eps=0.1)", episodes=3
    )
    by_object = rc.evaluate(maze_agent, gym.make(POINTMAZE), "uniform(eps=0.1)", episodes=3)
    # an object wrapped in a wrapper of the user's own is stepped itself, one episode at a time
    own = gym.wrappers.TransformReward(gym.make(POINTMAZE), lambda r: r)
    by_own = rc.evaluate(maze_agent, own, "uniform(eps=0.1)", episodes=3)
    assert goal_task(own).single and by_own.env_id.startswith("<")
    for r in (by_factory, by_object, by_own):
        assert np.array_equal(r.returns, ref.returns)
    assert by_object.env_id == POINTMAZE


def test_bad_envs_are_one_clear_usage_error(maze_agent):
    gym = import_gym()
    with pytest.raises(UsageError, match="not a goal-conditioned env"):
        rc.evaluate(maze_agent, "CartPole-v1")
    with pytest.raises(UsageError, match="not a goal-conditioned env"):
        rc.evaluate(maze_agent, lambda: gym.make("CartPole-v1"))
    with pytest.raises(UsageError, match="does not fit HandReach-v3"):
        rc.evaluate(maze_agent, "HandReach-v3")
    with pytest.raises(UsageError, match="env_kwargs must be a mapping"):
        rc.evaluate(maze_agent, POINTMAZE, env_kwargs=[1])
    with pytest.raises(UsageError, match="env_kwargs apply to an env id"):
        rc.evaluate(maze_agent, lambda: gym.make(POINTMAZE), env_kwargs={"continuing_task": False})
    # a maze that moves its goal once reached: refused when the env is made, before any step
    with pytest.raises(UsageError, match=r"moves its goal once it is reached \(reset_target"):
        goal_task(POINTMAZE, {**CORRIDOR, "reset_target": True})

    class MovesItsGoal(gym.Wrapper):  # another env that moves its goal: caught at that step
        def step(self, action):
            obs, *rest = self.env.step(action)
            self.t = getattr(self, "t", 0) + 1
            if self.t >= 3:
                obs = {**obs, "desired_goal": obs["desired_goal"] + 1.0}
            return (obs, *rest)

    with pytest.raises(UsageError, match="moved its desired goal during an episode"):
        rc.evaluate(maze_agent, lambda: MovesItsGoal(gym.make(POINTMAZE, **CORRIDOR)),
                    episodes=2)  # fmt: skip
    with pytest.raises(UsageError, match="no scripted expert for PointMaze_UMaze-v3: the experts"):
        collect(POINTMAZE, 2, expert_fraction=0.5)


def test_collect_with_a_noisy_agent_and_train_on_variable_length_data(tmp_path, maze_agent):
    """A noisy-agent dataset of a maze that ends episodes at the goal: saved with each
    episode's length, loaded back padded with its lengths, HER never samples past an
    episode's end, and a tiny training runs on it with the env's horizon."""
    from robustcheck.algos import TrainConfig
    from robustcheck.algos.training import train
    from robustcheck.data.dataset import load_dataset, save_dataset
    from robustcheck.data.her import HERSampler
    from robustcheck.defenses.registry import get_algorithm

    kwargs = {**CORRIDOR, "continuing_task": False}
    task = goal_task(POINTMAZE, kwargs)
    eps = collect(task, 6, seed=3, policy=maze_agent, noise=0.3)
    again = collect(task, 6, seed=3, policy=maze_agent, noise=0.3)
    assert np.array_equal(eps.actions, again.actions) and eps.short
    path = save_dataset(tmp_path / "d", eps, task, recipe={"policy": "agent0.3"})
    data = load_dataset(path, task)
    assert np.array_equal(data.lengths, eps.steps)
    for i, n in enumerate(eps.steps):
        assert np.array_equal(data.obs[i, : n + 1], eps.obs[i, : n + 1])
        assert np.array_equal(data.actions[i, :n], eps.actions[i, :n])
    batch = HERSampler(data, relabel=1.0, seed=0).sample(4096)
    reached = task.success(batch.ag2.numpy(), batch.g.numpy()) - 1.0
    assert np.array_equal(batch.r[:, 0].numpy(), reached)
    assert (batch.offset.numpy() >= 1).all()
    cfg = TrainConfig(epochs=1, cycles=1, batches=2, batch_size=64, eval_episodes=1,
                      eval_critic_updates=0)  # fmt: skip
    out = train(get_algorithm("gcsl"), data, task, cfg)
    assert out.log[0].eval_return is not None
    # what the dataset records beyond the registered kwargs: `train` makes its env so
    from robustcheck.data.dataset import dataset_env_kwargs

    assert dataset_env_kwargs(path, POINTMAZE) == {**CORRIDOR, "continuing_task": False}
    assert dataset_env_kwargs(path, "FetchReach-v4") is None


def test_minari_datasets_load_by_id_from_the_local_store_only(tmp_path, monkeypatch):
    from robustcheck.data.dataset import load_dataset, resolve_dataset, save_dataset

    eps = collect(POINTMAZE, 2, seed=0)
    store = tmp_path / "store"
    save_dataset(store / "test" / "umaze-v0", eps, POINTMAZE, recipe={"policy": "random"})
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(store))
    data = load_dataset("test/umaze-v0", POINTMAZE)
    assert np.array_equal(data.obs, eps.obs) and data.lengths is None
    assert data.success is not None  # the maze's success test, not Fetch's 0.05
    with pytest.raises(UsageError, match="never downloads"):
        resolve_dataset("pointmaze/no-such-v2")
    with pytest.raises(UsageError, match="collected on PointMaze_UMaze-v3, not FetchReach-v4"):
        load_dataset("test/umaze-v0", "FetchReach-v4")


@pytest.mark.slow
def test_scan_cli_on_pointmaze_with_env_kwargs(tmp_path, capsys, maze_agent, monkeypatch):
    pytest.importorskip("matplotlib")
    from robustcheck import plots
    from robustcheck.cli import main

    axes = []  # the plot's axes, caught before the PNG is written
    monkeypatch.setattr(plots, "save_png", lambda fig, path: axes.extend(fig.axes))
    ckpt = rc.agents.save(maze_agent, tmp_path / "pd.safetensors", env_id=POINTMAZE)
    out = tmp_path / "scan.json"
    kwargs = json.dumps({"continuing_task": False})
    code = main(["scan", str(ckpt), "--env", POINTMAZE, "--env-kwargs", kwargs,
                 "--episodes", "1", "--json", str(out), "--plot", str(tmp_path / "p.png")],
                )  # fmt: skip
    text = capsys.readouterr().out
    assert code == 0 and "300 steps, max 1.0" in text  # it ends at the goal: reward once
    # the plot's scale is this env's, not Fetch's 31.8
    assert "(max 1.0)" in axes[0].get_xlabel() and axes[0].get_xlim()[1] < 1.1
    doc = json.loads(out.read_text())
    assert doc["clean"]["horizon"] == 300 and doc["clean"]["env_kwargs"] == {
        "continuing_task": False
    }
    assert doc["clean"]["max_return"] == 1.0  # (attainable_return: not max_return(300))
    # what ran, at the top level too
    assert (doc["horizon"], doc["max_return"], doc["seeds"], doc["episodes"], doc["eps"]) == (
        300,
        1.0,
        [0],
        1,
        [0.1],
    )
    assert doc["env_kwargs"] == {"continuing_task": False}
    assert len(doc["attacks"]["0.1"]) == 9  # uniform, SA-FGSM/PGD (it has a critic), 6 SCR


def test_a_goal_env_of_your_own_reaches_the_cli_as_module_id(tmp_path, capsys, maze_agent,
                                                             monkeypatch):  # fmt: skip
    """``MODULE:ID`` (gym.make's syntax): the CLI imports the module that registers the
    env (from the working directory too, which the console script does not put on
    sys.path), and keeps the form in what it records: a dataset collected by another
    process loads on it, and a checkpoint of it scans; a module that does not import, or
    registers no such id, is one line."""
    import subprocess
    import sys

    from robustcheck.cli import main
    from robustcheck.data.dataset import load_dataset

    (tmp_path / "my_goal_envs.py").write_text(
        "import gymnasium as gym, gymnasium_robotics\n"
        f"maze = gym.spec({POINTMAZE!r})\n"
        "gym.register('MyMaze-v0', entry_point=maze.entry_point, kwargs=maze.kwargs,\n"
        "             max_episode_steps=300)\n"
    )
    env_id = "my_goal_envs:MyMaze-v0"
    script = str(Path(sys.executable).with_name("robustcheck"))  # (another process, here)
    data = tmp_path / "data"
    argv = [script, "collect", "--env", env_id, "--episodes", "2", "--out", str(data)]
    done = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    monkeypatch.syspath_prepend(str(tmp_path))
    assert len(load_dataset(data, env_id).actions) == 2  # (Minari recorded the bare id)
    ckpt = rc.agents.save(maze_agent, tmp_path / "pd.safetensors", env_id=env_id)
    out = tmp_path / "scan.json"
    code = main(["scan", str(ckpt), "--env", env_id, "--attack", "uniform(eps=0.1)",
                 "--episodes", "1", "--json", str(out)])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    doc = json.loads(out.read_text())
    assert doc["env_id"] == env_id and doc["horizon"] == 300
    capsys.readouterr()
    for bad, message in (
        ("no_such_module_here:MyMaze-v0", "cannot import 'no_such_module_here'"),
        ("my_goal_envs:Other-v0", "imports, but registers no env 'Other-v0'"),
    ):
        code = main(["scan", str(ckpt), "--env", bad, "--episodes", "1"])
        err = capsys.readouterr().err
        assert code == 2 and message in err, err
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--env", "CartPole-v1"], "not a goal-conditioned env"),
        (["--env", POINTMAZE, "--env-kwargs", "continuing_task=false"], "JSON object"),
        (["--env", POINTMAZE, "--env-kwargs", "[1]"], "JSON list, not an object"),
        (["--env", POINTMAZE, "--env-kwargs", '{"bogus": 1}'], "does not take the kwargs"),
        (["--env", POINTMAZE, "--env-kwargs", '{"max_episode_steps": "50"}'], "check them"),
        (["--env", POINTMAZE, "--env-kwargs", '{"continuing_task": "no"}'], "is a boolean"),
        (["--env-kwargs", '{"continuing_task": false}'], "--env-kwargs needs --env"),
    ],
)
def test_scan_cli_bad_env_input_is_one_line_exit_2(argv, message, capsys):
    from robustcheck.cli import main

    code = main(["scan", *argv])
    err = capsys.readouterr().err
    assert code == 2 and message in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


# -- thresholds and make kwargs follow the env, in every surface ------------------------------

MAZE = "PointMaze_UMaze-v3"  # 300 steps: the largest attainable return is 49.9, not Fetch's 31.8


def _maze_actor():
    from torch import nn

    from robustcheck import agents

    net = nn.Sequential(nn.Linear(6, 16), nn.ReLU(), nn.Linear(16, 2), nn.Tanh())
    return agents.from_torch(net, obs_dim=4, goal_dim=2, action_dim=2)


def test_radius_and_fix_thresholds_are_bounded_by_the_envs_own_maximum(tmp_path):
    import robustcheck as rc
    from robustcheck.errors import UsageError

    actor = _maze_actor()
    # 45 is attainable on the maze: refused only for the next reason (lo ≥ hi; --export)
    with pytest.raises(UsageError, match="lo must be < hi"):
        rc.robustness_radius(actor, MAZE, "uniform", min_return=45, lo=1.0, hi=0.5)
    with pytest.raises(UsageError, match=r"49\.9"):
        rc.robustness_radius(actor, MAZE, "uniform", min_return=60)
    req = rc.Requirement("uniform(eps=0.1)", 45.0)
    with pytest.raises(UsageError, match="--export sb3"):
        rc.fix_agent(actor, [req], tmp_path / "x.safetensors", env_id=MAZE, export="sb3")
    with pytest.raises(UsageError, match=r"can never be met.*49\.9"):
        rc.fix_agent(actor, [rc.Requirement("uniform(eps=0.1)", 60.0)],
                     tmp_path / "x.safetensors", env_id=MAZE)  # fmt: skip
    # a maze that ends at its goal earns the reward once: 2 can never be met there
    with pytest.raises(UsageError, match=r"can never be met.* is 1\.0"):
        rc.fix_agent(actor, [rc.Requirement("uniform(eps=0.1)", 2.0)], tmp_path / "x.safetensors",
                     env_id=MAZE, env_kwargs={"continuing_task": False})  # fmt: skip
    assert list(tmp_path.iterdir()) == []


def test_fix_refuses_bad_env_kwargs_before_any_work(tmp_path):
    import robustcheck as rc
    from robustcheck.errors import UsageError

    with pytest.raises(UsageError):
        rc.fix_agent(_maze_actor(), [rc.Requirement("uniform(eps=0.1)", 1.0)],
                     tmp_path / "x.safetensors", env_id=MAZE,
                     env_kwargs={"no_such_kwarg": 1}, say=lambda _: None)  # fmt: skip
    assert list(tmp_path.iterdir()) == []


def test_import_records_the_env_kwargs_of_an_sb3_model(tmp_path, capsys):
    sb3 = pytest.importorskip("stable_baselines3")
    from robustcheck.checkpoint import load_tensors
    from robustcheck.cli import main
    from robustcheck.envs import import_gym

    kwargs = {"continuing_task": False}
    model = sb3.TD3("MultiInputPolicy", import_gym().make(MAZE, **kwargs),
                    policy_kwargs={"net_arch": [16]}, buffer_size=10, device="cpu")  # fmt: skip
    model.save(tmp_path / "m.zip")
    out = tmp_path / "m.safetensors"
    code = main(["import", str(tmp_path / "m.zip"), "--env", MAZE, "--env-kwargs",
                 json.dumps(kwargs), "--out", str(out)])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    meta = load_tensors(out)[1]
    assert meta["env_id"] == MAZE and meta["env_kwargs"] == kwargs
    # on its own env, named or not, the agent is evaluated with the kwargs it records
    assert rc.evaluate(str(out), MAZE, None, episodes=1).env_kwargs == kwargs
    assert rc.evaluate(str(out), MAZE, None, episodes=1, env_kwargs={}).env_kwargs is None
    for env in ([], ["--env", MAZE]):
        code = main(["scan", str(out), *env, "--attack", "none", "--episodes", "1",
                     "--json", str(tmp_path / "s.json")])  # fmt: skip
        assert code == 0 and json.loads((tmp_path / "s.json").read_text())["clean"][
            "env_kwargs"] == kwargs  # fmt: skip


def test_train_plots_on_the_envs_own_scale(tmp_path, capsys, monkeypatch):
    """``train --plot`` (with or without --env-kwargs) draws the return per epoch against
    the env's attainable maximum: 1.0 for a maze that ends at its goal."""
    pytest.importorskip("matplotlib")
    from robustcheck import plots
    from robustcheck.cli import main

    axes = []
    monkeypatch.setattr(plots, "save_png", lambda fig, path: axes.extend(fig.axes))
    kwargs = json.dumps({**CORRIDOR, "continuing_task": False})
    data = tmp_path / "d"
    assert main(["collect", "--env", POINTMAZE, "--env-kwargs", kwargs, "--episodes", "4",
                 "--out", str(data)]) == 0  # fmt: skip
    small = ["--epochs", "1", "--cycles", "1", "--batches", "2", "--batch-size", "32",
             "--eval-episodes", "1"]  # fmt: skip
    for i, extra in enumerate(([], ["--env-kwargs", kwargs])):  # recorded in the data, or given
        code = main(["train", "--env", POINTMAZE, "--algo", "ddpg", "--dataset", str(data),
                     "--out", str(tmp_path / f"a{i}.safetensors"), "--plot",
                     str(tmp_path / f"a{i}.png"), *small, *extra])  # fmt: skip
        assert code == 0, capsys.readouterr().err
        assert "(max 1.0)" in axes[-1].get_ylabel() and axes[-1].get_ylim()[1] < 1.1
    assert "continuing_task" in axes[-1].get_title()


def test_every_face_makes_the_env_an_agent_records(tmp_path, maze_agent, monkeypatch, capsys):
    """An agent trained on a maze that ends at its goal records those kwargs; zoo add,
    the results page's scan, certification and collect --policy agent make that env
    (returns ≤ 1, episodes that end), as rc.evaluate and scan do."""
    from robustcheck import results
    from robustcheck.cli import main
    from robustcheck.data.dataset import dataset_env_kwargs
    from robustcheck.scan import certify
    from robustcheck.zoo import Zoo

    kwargs = {**CORRIDOR, "continuing_task": False}
    root = tmp_path / "zoo"
    (root / POINTMAZE).mkdir(parents=True)
    path = rc.agents.save(maze_agent, root / POINTMAZE / "pd.safetensors", env_id=POINTMAZE,
                          meta={"env_kwargs": kwargs})  # fmt: skip
    own = rc.evaluate(str(path), POINTMAZE, episodes=2)
    assert own.max_return == 1.0 and own.env_kwargs == kwargs
    from robustcheck.assertions import format_table

    env_row = next(line for line in format_table(own).splitlines() if " env " in line)
    assert '"continuing_task": false' in env_row and "(300 steps, max return 1.00)" in env_row
    entry = Zoo(root).add(f"{POINTMAZE}/pd", path, seeds=[0], episodes=2)
    assert entry["clean"]["mean"] == own.mean <= 1.0 and entry["env_kwargs"] == kwargs
    assert main(["zoo", "list", "--zoo", str(root)]) == 0  # its return is of 1.0, not 31.8
    row = next(line for line in capsys.readouterr().out.splitlines() if f"{POINTMAZE}/pd" in line)
    assert "│ 1.0 " in row

    monkeypatch.setattr(results, "EPISODES", 1)
    monkeypatch.setattr(results, "SEEDS", [0])
    doc = results.measure_scan(rc.agents.load(path), f"{POINTMAZE}/pd")
    assert all(max(map(max, c["returns"])) <= 1.0 for c in [doc["clean"], *doc["columns"].values()])

    cert = certify(rc.agents.load(path), POINTMAZE, 0.1, episodes=2)  # its own env, its steps
    assert 0 < cert.n_states < 2 * 300  # the episodes ended at their goals
    assert cert.env_kwargs == kwargs and cert.report_record(1.0, "max")["env_kwargs"] == kwargs
    registered = certify(rc.agents.load(path), POINTMAZE, 0.1, episodes=2, env_kwargs={})
    assert registered.n_states == 2 * 300 and registered.env_kwargs is None  # as asked

    data = tmp_path / "d"
    assert main(["collect", "--env", POINTMAZE, "--policy", "agent", "--agent", str(path),
                 "--episodes", "2", "--out", str(data)]) == 0  # fmt: skip
    assert "env kwargs from pd" in capsys.readouterr().err
    assert dataset_env_kwargs(str(data), POINTMAZE) == kwargs


@pytest.mark.slow
def test_reproduce_runs_the_protocol_on_the_env_made_with_its_kwargs(tmp_path, capsys):
    """reproduce --env-kwargs: data, trainings and scans on the maze that ends at its goal
    (every return ≤ 1); each seed records the kwargs, and the recorded collect command
    makes the very dataset the seeds trained on."""
    from robustcheck.checkpoint import load_agent_file
    from robustcheck.cli import main
    from robustcheck.data.dataset import load_dataset

    kwargs = {**CORRIDOR, "continuing_task": False}
    out = tmp_path / "rep"
    code = main(["reproduce", "--env", POINTMAZE, "--env-kwargs", json.dumps(kwargs), "--algo",
                 "ddpg", "--seeds", "0", "--out-dir", str(out), "--episodes", "1",
                 "--data-episodes", "4", "--epochs", "1", "--cycles", "1", "--batches", "2",
                 "--batch-size", "32", "--eval-episodes", "1", "--threads", "1"])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    doc = json.loads((out / "reproduce.json").read_text())
    assert doc["env_kwargs"] == kwargs and max(doc["per_seed"]["0"].values()) <= 1.0
    _, meta = load_agent_file(out / "ddpg-seed0.safetensors")
    assert meta["env_kwargs"] == kwargs
    collect_cmd = shlex.split(meta["dataset"]["recipe"]["command"])
    assert "--env-kwargs" in collect_cmd
    assert main([*collect_cmd[1:-1], str(tmp_path / "again")]) == 0
    task = goal_task(POINTMAZE, kwargs)
    a, b = (load_dataset(p, task) for p in (meta["dataset"]["path"], tmp_path / "again"))
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
