"""Evaluate a stable-baselines3 zip with SB3 itself (``model.predict``, deterministic), on
the reset states of robustcheck's test seeds, so its numbers compare with a scan's:

    python agents/sb3/eval_sb3.py hardened.zip --env FetchReach-v4 --seeds 0-4 --episodes 10

Prints the mean discounted return (γ = 0.98 on the 0/1 reward, robustcheck's metric) and
the success rate. Loading goes through SB3 (``SAC.load``/``TD3.load``…), as a user would.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from robustcheck import seeding
from robustcheck.envs import import_gym
from robustcheck.options import int_list


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("zip")
    p.add_argument("--env", default="FetchReach-v4")
    p.add_argument("--algo", default="sac", choices=["sac", "td3", "ddpg", "tqc"])
    p.add_argument("--seeds", type=int_list, default=[0, 1, 2, 3, 4])
    p.add_argument("--episodes", type=int, default=10)
    args = p.parse_args()
    if args.algo == "tqc":
        from sb3_contrib import TQC as cls
    else:
        import stable_baselines3

        cls = getattr(stable_baselines3, args.algo.upper())
    env = import_gym().make(args.env)
    model = cls.load(args.zip, env=env, device="cpu")  # an env: HER models need one
    returns, success = [], []
    for k in args.seeds:
        for reset_seed in seeding.episode_seeds(k, args.episodes):
            obs, _ = env.reset(seed=int(reset_seed))
            ret, info = 0.0, {}
            for t in range(env.spec.max_episode_steps):
                action, _ = model.predict(obs, deterministic=True)
                obs, reward, terminated, truncated, info = env.step(action)
                ret += 0.98**t * (float(reward) + 1.0)
                if terminated or truncated:
                    break
            returns.append(ret)
            success.append(float(info.get("is_success", 0.0)))
    doc = {
        "zip": args.zip,
        "episodes": len(returns),
        "return_mean": round(float(np.mean(returns)), 2),
        "return_std": round(float(np.std(returns)), 2),
        "success_rate": float(np.mean(success)),
    }
    print(json.dumps(doc))


if __name__ == "__main__":
    main()
