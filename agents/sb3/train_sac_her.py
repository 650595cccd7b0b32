"""Train the stable-baselines3 agent that robustcheck's "bring your own agent" path is
measured on: SAC + HER on FetchReach-v4, as a user would train it (not robustcheck code).

    python agents/sb3/train_sac_her.py --steps 10000 --seed 0  # default --out: see below

Prints SB3's own evaluation (success rate and discounted 0/1 return over 50 episodes) and
writes it beside the zip as JSON.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import SAC, HerReplayBuffer

from robustcheck.envs import import_gym


def sb3_evaluation(model: SAC, env_id: str, episodes: int = 50, seed: int = 1000) -> dict:
    """SB3's deterministic policy on the stock env: final success and γ=0.98 return."""
    env = import_gym().make(env_id)
    success, returns = [], []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        ret = 0.0
        for t in range(50):
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, _, _, info = env.step(action)
            ret += 0.98**t * (float(reward) + 1.0)
        success.append(float(info["is_success"]))
        returns.append(ret)
    return {"success_rate": float(np.mean(success)), "return_mean": float(np.mean(returns)),
            "episodes": episodes, "seed": seed}  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--env", default="FetchReach-v4")
    p.add_argument("--steps", type=int, default=10_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="agents/sb3/FetchReach-v4-sac-her.zip")
    args = p.parse_args()
    torch.set_num_threads(1)
    env = import_gym().make(args.env)
    model = SAC(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"},
        learning_starts=1000,
        seed=args.seed,
        verbose=0,
    )
    t0 = time.perf_counter()
    model.learn(total_timesteps=args.steps)
    wall = time.perf_counter() - t0
    model.save(args.out)
    doc = {"env_id": args.env, "steps": args.steps, "seed": args.seed, "train_s": round(wall, 1),
           "command": f"python agents/sb3/train_sac_her.py --steps {args.steps} --seed "
                      f"{args.seed} --out {args.out}",
           "sb3_evaluation": sb3_evaluation(model, args.env)}  # fmt: skip
    Path(args.out).with_suffix(".json").write_text(json.dumps(doc, indent=1) + "\n")
    print(json.dumps(doc, indent=1))


if __name__ == "__main__":
    main()
