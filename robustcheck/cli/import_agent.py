"""``robustcheck import``: convert a stable-baselines3 zip into a robustcheck checkpoint.

``robustcheck import model.zip --env FetchReach-v4 [--vecnormalize vecnormalize.pkl]
[--algo sac] --out agent.safetensors [--overwrite]``. Nothing is unpickled: the weights
come from ``policy.pth`` (tensors only), the settings from the zip's JSON, the
VecNormalize statistics from the pickle's opcodes. The output path is checked first; an
existing file is refused without ``--overwrite``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from robustcheck.cli.common import Context
from robustcheck.errors import UsageError, not_a_file
from robustcheck.options import ENV_KWARGS_HELP, env_kwargs

HELP = "convert a stable-baselines3 TD3/DDPG/SAC/TQC zip into a robustcheck checkpoint"


def add_parser(sub: Any) -> argparse.ArgumentParser:
    p = sub.add_parser("import", help=HELP, description=HELP)
    p.add_argument("model", help="the SB3 model zip (model.save(...)'s file)")
    p.add_argument("--env", required=True, help="env id the model was trained on")
    p.add_argument(
        "--env-kwargs", dest="env_kwargs", type=env_kwargs, default=None, help=ENV_KWARGS_HELP
    )
    p.add_argument(
        "--vecnormalize",
        default=None,
        metavar="PKL",
        help="the VecNormalize.save file it was trained behind (folded into the normaliser)",
    )
    p.add_argument(
        "--algo",
        default=None,
        choices=["td3", "ddpg", "sac", "tqc"],
        help="the algorithm (default: inferred from the weights and settings)",
    )
    p.add_argument("--out", required=True, help="the checkpoint to write (.safetensors)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    return p


def run(args: argparse.Namespace, ctx: Context) -> int:
    """Check the output, convert, save, and print what was read."""
    from robustcheck import agents
    from robustcheck.checkpoint import file_sha256
    from robustcheck.cli.common import env_task
    from robustcheck.envs import check_env_id

    env_id = check_env_id(args.env)
    env = env_task(env_id, args.env_kwargs)  # the make kwargs checked before any work
    out = agents.check_out_path(args.out, overwrite=args.overwrite, flag="--out")
    model = Path(args.model)
    if not model.is_file():
        raise UsageError(not_a_file(model, str(model), "give the zip model.save() wrote"))
    if out.resolve() == model.resolve() or (
        args.vecnormalize and out.resolve() == Path(args.vecnormalize).resolve()
    ):
        raise UsageError(f"--out {out} would overwrite an input: choose another path")
    agent = agents.from_sb3(model, env, args.algo, vecnormalize=args.vecnormalize)
    extra = {"command": ctx.command}
    if args.env_kwargs:
        extra["env_kwargs"] = args.env_kwargs
    agents.save(agent, out, env_id, overwrite=args.overwrite, meta=extra)
    rows = {"model": f"{model} (sha256 {agent.meta['sha256'][:12]}…)"}
    if agent.meta.get("sb3_version"):
        rows["stable-baselines3"] = str(agent.meta["sb3_version"])
    rows["env"] = env_id
    rows.update(agent.describe())
    rows["wrote"] = f"{out} (sha256 {file_sha256(out)[:12]}…)"
    width = max(map(len, rows))
    for k, v in rows.items():
        print(f"{k + ':':<{width + 1}} {v}")
    return 0
