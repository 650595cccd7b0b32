"""Save and resume a training: the checkpoint ``<out>``, the resume state
``<out>.state`` and the logs ``<out>.log.csv``/``.json``, each written atomically after
every epoch, so a killed run leaves the last finished epoch and ``resume`` continues it
bit for bit."""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from robustcheck.algos.base import Algorithm, trainer_state
from robustcheck.algos.callbacks import TrainCallback
from robustcheck.algos.config import TrainConfig
from robustcheck.algos.rows import EpochRow, write_log
from robustcheck.algos.run import TrainRun
from robustcheck.checkpoint import load_tensors, save_agent, save_tensors
from robustcheck.data.dataset import Transitions
from robustcheck.errors import UsageError


class Checkpointer:
    """Writes a training's files after each epoch and reads them back to resume.

    ``meta`` goes into every checkpoint it writes (beside the env, the algorithm and the
    config, which the loop records); ``resume`` continues from ``<out>.state``.
    """

    def __init__(
        self, out: str | Path, *, meta: dict[str, Any] | None = None, resume: bool = False
    ):
        self.out = Path(out)
        self.meta = dict(meta or {})
        self.resume = resume

    @property
    def state_path(self) -> Path:
        """The resume state beside the checkpoint."""
        return self.out.with_name(self.out.name + ".state")

    def restore(self, run: TrainRun, callbacks: TrainCallback) -> int:
        """Load the resume state into ``run`` and ``callbacks``; returns the next epoch."""
        if not self.state_path.exists():
            raise UsageError(
                f"nothing to resume: {self.state_path} does not exist (train without --resume)"
            )
        tensors, st = load_tensors(self.state_path)
        check_resumable(st, self.state_path, run.spec.name, run.cfg, run.data)
        _restore_state(run.algo, tensors)
        _set_rng_state(tensors, run.device)
        run.sampler.set_state(st["sampler"])
        run.log = [EpochRow.from_dict(r) for r in st["log"]]
        callbacks.restore(tensors, st)
        return int(st["epoch"]) + 1

    def save_epoch(self, run: TrainRun, row: EpochRow, callbacks: TrainCallback) -> None:
        """The log, the checkpoint (``row`` as its ``final``) and the resume state."""
        write_log(self.out, run.log)
        self._save_agent(run, row.epoch + 1, row)
        cb_tensors, cb_meta = callbacks.state()
        save_tensors(
            self.state_path,
            {**_flatten_state(run.algo), **_rng_state(run.device), **cb_tensors},
            {
                "epoch": row.epoch,
                "log": [r.to_dict() for r in run.log],
                "sampler": run.sampler.state(),
                "config": asdict(run.cfg),
                "algo": run.spec.name,
                "data": data_fingerprint(run.data),
                **cb_meta,
            },
        )

    def save_final(self, run: TrainRun) -> None:
        """The checkpoint of the finished training (``run.final`` as its ``final``)."""
        self._save_agent(run, len(run.log), run.final)

    def finish(self, run: TrainRun) -> None:
        """Mark the checkpoint finished: until then it is an epoch's snapshot, which a kill
        may leave behind and which loading refuses outside ``--resume``."""
        self._save_agent(run, len(run.log), run.final, finished=True)

    def _save_agent(
        self, run: TrainRun, epochs_done: int, final: EpochRow | None, finished: bool = False
    ) -> None:
        save_agent(
            self.out,
            run.agent,
            trainer=trainer_state(run.algo),
            meta={
                **run.meta,
                "epochs_done": epochs_done,
                "final": final.to_dict() if final else {},
                "finished": finished,
            },
        )


def _flatten_state(algo: Algorithm) -> dict[str, torch.Tensor]:
    out: dict[str, torch.Tensor] = {}
    for name, mod in algo.modules().items():
        for k, v in mod.state_dict().items():
            out[f"module.{name}.{k}"] = v
    for name, opt in algo.optimizers().items():
        st = opt.state_dict()
        for pid, pstate in st["state"].items():
            for k, v in pstate.items():
                out[f"optim.{name}.{pid}.{k}"] = torch.as_tensor(v)
    return out


def _rng_state(device: torch.device) -> dict[str, torch.Tensor]:
    """The generators a run draws from: the CPU's, and on CUDA the device's (GoFAR's
    mixing weights and the attacks' random starts are drawn where the batch lives)."""
    out = {"rng.torch": torch.get_rng_state()}
    if device.type == "cuda":
        out["rng.cuda"] = torch.cuda.get_rng_state(device)
    return out


def _set_rng_state(tensors: dict[str, torch.Tensor], device: torch.device) -> None:
    """Restore :func:`_rng_state`; a state saved on another device leaves the CUDA
    generator as seeded (that resume continues the run, not bit for bit)."""
    torch.set_rng_state(tensors["rng.torch"])
    if device.type == "cuda" and "rng.cuda" in tensors:
        torch.cuda.set_rng_state(tensors["rng.cuda"], device)


def _restore_state(algo: Algorithm, tensors: dict[str, torch.Tensor]) -> None:
    for name, mod in algo.modules().items():
        prefix = f"module.{name}."
        mod.load_state_dict(
            {k[len(prefix) :]: v for k, v in tensors.items() if k.startswith(prefix)}
        )
    for name, opt in algo.optimizers().items():
        st = opt.state_dict()
        prefix = f"optim.{name}."
        for key, v in tensors.items():
            if key.startswith(prefix):
                pid, k = key[len(prefix) :].split(".", 1)
                st["state"].setdefault(int(pid), {})[k] = v.clone()
        opt.load_state_dict(st)  # moves the saved (CPU) state onto the parameters' device


def data_fingerprint(data: Transitions) -> str:
    """A cheap identity of a dataset (shapes and every episode's first step and goal):
    what a resumed training must be given again."""
    h = hashlib.sha256(repr((data.obs.shape, data.actions.shape)).encode())
    for part in (data.obs[:, 0], data.g[:, 0], data.actions[:, 0]):
        h.update(np.ascontiguousarray(part).tobytes())
    return h.hexdigest()


def settings_diff(saved: dict[str, Any], cfg: TrainConfig, free: tuple[str, ...] = ()) -> str:
    """``"key old → new, …"`` for each setting of ``cfg`` that a recorded config (a resume
    state's, a checkpoint's ``meta["train"]``) holds otherwise, ``free`` ones aside; ``""``
    when none differs (keys the record predates are not compared)."""
    now = json.loads(json.dumps(asdict(cfg)))  # as the record stored it (tuples → lists)
    changed = [k for k, v in now.items() if k in saved and k not in free and saved[k] != v]
    return ", ".join(f"{k} {saved[k]!r} → {now[k]!r}" for k in changed)


def check_resumable(
    st: dict[str, Any], path: Path, algo: str, cfg: TrainConfig, data: Transitions
) -> None:
    """Refuse to continue a training with another algorithm, settings or dataset (states
    written before these were recorded are not checked)."""
    if st.get("algo", algo) != algo:
        raise UsageError(
            f"{path} is a training of {st['algo']}, not {algo}: resume with --algo "
            f"{st['algo']}, or start over with --overwrite"
        )
    # a longer or shorter budget: the same run
    diff = settings_diff(st.get("config") or {}, cfg, free=("epochs", "patience", "min_epochs"))
    if diff:
        raise UsageError(
            f"{path} was started with other settings ({diff}): resume with the same "
            "options, or start over with --overwrite"
        )
    if st.get("data", data_fingerprint(data)) != data_fingerprint(data):
        raise UsageError(
            f"{path} was started on another dataset: resume with the same --dataset, or "
            "start over with --overwrite"
        )
