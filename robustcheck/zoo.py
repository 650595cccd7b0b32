"""The agent zoo: trained checkpoints and their manifests, found along a search path.

A zoo directory holds ``manifest.json`` listing every agent by name (``<env id>/<algo>``,
e.g. ``FetchReach-v4/ddpg``) with its file, the exact ``robustcheck collect`` /
``robustcheck train`` commands that made it, and its measured clean return.

:class:`Zoo` is an explicit object: the CLI, the plugin and library calls build one and
pass it down; nothing here reads or writes configuration behind the caller's back except
:meth:`Zoo.discover`, which reads (never writes) ``ROBUSTCHECK_ZOO``. The search path, in
order (the first directory naming an agent wins):

1. directories given explicitly (``--zoo``, ``--robustcheck-zoo``, ``Zoo.discover(DIR)``);
2. ``$ROBUSTCHECK_ZOO`` (one directory, or several separated by ``os.pathsep``);
3. the repository checkout's ``agents/``, when robustcheck runs from a checkout;
4. the agents packaged in the wheel (the default agent and what ``examples/`` needs).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shlex
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from filelock import FileLock

from robustcheck import agents
from robustcheck.agent import LoadedAgent
from robustcheck.checkpoint import atomic_write_bytes, load_agent_file
from robustcheck.errors import CheckpointError, UsageError, did_you_mean, missing_zoo

DEFAULT_AGENT = "FetchReach-v4/ddpg"
"""The embedded default: what ``robustcheck scan`` attacks with no arguments."""

ENV_VAR = "ROBUSTCHECK_ZOO"
"""Environment variable naming extra zoo directories (read by :meth:`Zoo.discover`)."""

PACKAGED = Path(__file__).resolve().parent / "_agents"
"""The zoo inside the installed package: the default agent(s)."""

_NAME = re.compile(r"[A-Za-z0-9_.+\-]+/[A-Za-z0-9_.+\-]+")
"""A zoo name: the env id, then the agent's name (``FetchReach-v4/gofar+auto.scratch``)."""
FULL_ZOO_HINT = (
    "the full zoo is the repository's agents/ (pass --zoo DIR or set ROBUSTCHECK_ZOO to use it)"
)
"""What a user of the installed wheel alone is told when a zoo agent is not there."""
CHECKOUT = Path(__file__).resolve().parents[1] / "agents"
"""The full zoo of a repository checkout (absent in an installed wheel)."""


@dataclass(frozen=True)
class ZooDir:
    """One directory on the zoo search path and why it is there."""

    path: Path
    """The directory (holding ``manifest.json``)."""
    source: str
    """``explicit``, ``$ROBUSTCHECK_ZOO``, ``checkout`` or ``package``."""

    @property
    def writable(self) -> bool:
        """Whether ``zoo add``/``remove`` and ``results`` may write here (never the
        installed package's own data)."""
        return self.source != "package"


def scan_path(name: str, root: Path) -> Path:
    """Where a zoo directory caches one agent's scan (``robustcheck results``)."""
    return root / "results" / f"scan-{name.replace('/', '-')}.json"


def add_command(name: str, rel: Path | str, seeds: Sequence[int], episodes: int, root: Path) -> str:
    """The ``robustcheck zoo add`` command that re-measures an entry: its seeds, its
    episodes when not the default 10, and ``--zoo`` for a zoo other than the checkout's.

    Example:
        >>> add_command("E/a", "E/a.safetensors", [0, 1], 10, CHECKOUT)
        'robustcheck zoo add E/a E/a.safetensors --seeds 0,1'
        >>> add_command("E/a", "E/a.safetensors", [0], 2, Path("/data/myzoo"))
        'robustcheck zoo add E/a E/a.safetensors --seeds 0 --episodes 2 --zoo /data/myzoo'
    """
    words = ["robustcheck", "zoo", "add", name, str(rel), "--seeds", ",".join(map(str, seeds))]
    if episodes != 10:
        words += ["--episodes", str(episodes)]
    if Path(root).resolve() != CHECKOUT.resolve():  # (absolute: it runs from anywhere)
        words += ["--zoo", str(Path(root).resolve())]
    return shlex.join(words)


def read_manifest(root: Path) -> dict[str, dict[str, Any]]:
    """``root/manifest.json`` as ``{name: entry}`` (empty when the file is absent)."""
    path = root / "manifest.json"
    if not path.exists():
        return {}
    try:
        doc = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise UsageError(f"{path} is not valid JSON ({e}): restore it from git") from None
    agents = doc.get("agents") if isinstance(doc, dict) else None
    if not isinstance(agents, dict):
        raise UsageError(f'{path} has no "agents" object: restore it from git')
    return agents


def stale_defended(entries: dict[str, dict[str, Any]]) -> dict[str, str]:
    """``{name: why}`` of the defended entries (``<plain>+<defence>``) that were made from
    an earlier agent of their plain name: a fix records its input's sha256 (``parent``),
    which must be the plain entry's; a defended agent trained from scratch records its
    data recipe, which must be the plain entry's (the data-deciding flags of the collect
    commands: where the data was written does not matter)."""
    out = {}
    for name, entry in entries.items():
        plain = name.split("+")[0]
        base = entries.get(plain) if "+" in name else None
        if base is None:
            continue
        was = (entry.get("parent") or {}).get("sha256")
        if was and was != base.get("sha256"):
            now = str(base.get("sha256", "?"))[:8]
            out[name] = f"hardened from an earlier {plain} (sha256 {was[:8]}…, now {now}…)"
        elif not was and _data(entry) != _data(base):
            out[name] = f"trained on other data than {plain} ({entry.get('collect_command')})"
    return out


def _data(entry: dict[str, Any]) -> dict[str, str] | None:
    """What decides an entry's dataset (its collect command's recipe flags; ``None``
    without a command, e.g. an imported agent)."""
    from robustcheck.data.collect import command_recipe

    command = entry.get("collect_command")
    return command_recipe(command, with_defaults=True) if command else None


class Zoo:
    """Zoo directories searched in order; ``Zoo(root)`` is exactly one directory.

    Example:
        >>> from robustcheck.zoo import Zoo
        >>> zoo = Zoo.discover()
        >>> "FetchReach-v4/ddpg" in zoo
        True
        >>> zoo.load("FetchReach-v4/ddpg").env_id
        'FetchReach-v4'
    """

    def __init__(self, root: str | Path | Sequence[ZooDir]):
        if isinstance(root, (str, Path)):
            dirs: tuple[ZooDir, ...] = (ZooDir(Path(root), "explicit"),)
        else:
            dirs = tuple(root)
        self.dirs = dirs
        self.missing: tuple[ZooDir, ...] = ()
        """Given directories (``--zoo``, ``$ROBUSTCHECK_ZOO``) that do not exist: reading
        the zoo is refused while there are any (:meth:`discover`)."""

    @classmethod
    def discover(
        cls,
        explicit: str | Path | Iterable[str | Path] | None = None,
        environ: Mapping[str, str] | None = None,
        *,
        create: bool = False,
    ) -> Zoo:
        """The search path (see the module docstring); ``environ`` defaults to
        ``os.environ`` and is only read. A given directory (``explicit``, or one of
        ``$ROBUSTCHECK_ZOO``) that does not exist makes every lookup by name a
        :class:`UsageError` (a misspelt zoo would fall through to another zoo's agent of
        the same name; a checkpoint file still loads), unless ``create``: a zoo ``add``
        is about to make."""
        environ = os.environ if environ is None else environ
        if isinstance(explicit, (str, Path)):
            explicit = [explicit] if str(explicit) else []
        dirs: list[ZooDir] = [ZooDir(Path(p), "explicit") for p in explicit or ()]
        for part in environ.get(ENV_VAR, "").split(os.pathsep):
            if part.strip():
                dirs.append(ZooDir(Path(part), "$" + ENV_VAR))
        missing = () if create else tuple(d for d in dirs if not d.path.is_dir())
        if (CHECKOUT / "manifest.json").exists():
            dirs.append(ZooDir(CHECKOUT, "checkout"))
        dirs.append(ZooDir(PACKAGED, "package"))
        unique: dict[Path, ZooDir] = {}
        for d in dirs:
            unique.setdefault(d.path.resolve(), d)
        zoo = cls(list(unique.values()))
        zoo.missing = missing
        return zoo

    def __repr__(self) -> str:
        return "Zoo(" + ", ".join(f"{d.path} [{d.source}]" for d in self.dirs) + ")"

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and name in self.entries()

    # -- reading ------------------------------------------------------------------------------
    @property
    def root(self) -> Path:
        """The first writable directory: where ``add``, ``remove`` and ``results`` write."""
        for d in self.dirs:
            if d.writable:
                return d.path
        raise UsageError(
            "no writable zoo directory (the installed package's agents are read-only): pass "
            "--zoo DIR (or set ROBUSTCHECK_ZOO) to choose one"
        )

    def entries(self) -> dict[str, dict[str, Any]]:
        """Every agent on the search path: ``{name: entry}``, the first directory winning."""
        return {name: entry for name, (entry, _) in self._located().items()}

    def source_of(self, name: str) -> ZooDir:
        """The directory an agent is found in."""
        located = self._located()
        if name not in located:
            raise self._unknown(name)
        return located[name][1]

    def _located(self) -> dict[str, tuple[dict[str, Any], ZooDir]]:
        for d in self.missing:
            raise missing_zoo(d.path, "--zoo" if d.source == "explicit" else "$" + ENV_VAR)
        out: dict[str, tuple[dict[str, Any], ZooDir]] = {}
        for d in self.dirs:
            for name, entry in read_manifest(d.path).items():
                out.setdefault(name, (entry, d))
        return out

    @property
    def packaged_only(self) -> bool:
        """Whether the search path holds only the installed package's default agents."""
        return all(d.source == "package" for d in self.dirs)

    def _full_zoo_hint(self) -> str:
        return f"; {FULL_ZOO_HINT}" if self.packaged_only else ""

    def _unknown(self, name: str) -> UsageError:
        known = _some(self.entries())
        return UsageError(
            f"{name!r} is not in the zoo: `robustcheck zoo list` names them ({known})"
            + self._full_zoo_hint()
            + (f".{guess}" if (guess := did_you_mean(name, self.entries())) else "")
        )

    def resolve(self, name_or_path: str | Path) -> tuple[Path, str]:
        """A zoo name or a checkpoint path → ``(file, display name)``."""
        ref = str(name_or_path)
        path = Path(ref)
        if path.suffix == ".safetensors" and path.is_file():  # (no zoo name is a file name)
            return path, path.stem
        located = self._located()
        if ref in located:
            entry, d = located[ref]
            return d.path / entry["file"], ref
        if path.suffix == ".safetensors" or path.exists():
            return path, path.stem if path.exists() else ref
        known = _some(located)
        guess = did_you_mean(ref, located).replace(" Did", "did") + " "  # (mid-sentence)
        raise UsageError(
            f"{ref!r} is neither a zoo agent nor a file: {guess.lstrip()}"
            f"zoo agents are {known}" + self._full_zoo_hint()
        )

    def load(self, name_or_path: str | Path) -> LoadedAgent:
        """Load a zoo agent or a checkpoint file with its metadata. A zoo agent's file must
        be the one its entry records (sha256): one trained again in place, or being
        trained, would otherwise be reported under the entry's clean return and recipe."""
        path, name = self.resolve(name_or_path)
        agent, meta = load_agent_file(path)
        # (a file is named by its stem: only a name looks up a record)
        entry = self._located().get(name, ({}, None))[0] if str(name_or_path) == name else {}
        recorded = entry.get("sha256")
        if recorded and meta.get("sha256") != recorded:
            raise CheckpointError(
                f"zoo agent {name}: its file {path} is not the one its entry records "
                f"(sha256 {str(meta.get('sha256'))[:12]}…, recorded {recorded[:12]}…), e.g. "
                f"trained again in place: record it with `robustcheck zoo add {name} {path}` "
                "or restore the recorded file"
            )
        return LoadedAgent(agent, {**meta, "name": name})

    def paper_numbers(self) -> dict[str, Any]:
        """``paper_numbers.json`` of the first directory that has one: the paper's
        Tables 1–3 (empty if none has it)."""
        for d in self.dirs:
            path = d.path / "paper_numbers.json"
            if path.exists():
                return dict(json.loads(path.read_text()))
        return {}

    # -- writing ------------------------------------------------------------------------------
    def write_entry(self, name: str, entry: dict[str, Any]) -> None:
        """Add or replace one manifest entry of :attr:`root` (atomically, under the
        manifest's lock: concurrent writers lose no entry)."""
        with self._locked():
            entries = read_manifest(self.root)
            entries[name] = entry
            self._write(entries)

    def _locked(self) -> FileLock:
        """The lock every read-modify-write of :attr:`root`'s manifest holds."""
        # beside the temp files, not in the zoo: a lock file left behind clutters nothing
        key = hashlib.sha256(str(self.root.resolve()).encode()).hexdigest()[:16]
        return FileLock(str(Path(tempfile.gettempdir()) / f"robustcheck-manifest-{key}.lock"))

    def _write(self, entries: dict[str, dict[str, Any]]) -> None:
        doc = {"agents": dict(sorted(entries.items()))}
        atomic_write_bytes(self.root / "manifest.json", (json.dumps(doc, indent=2) + "\n").encode())

    def remove(self, name: str) -> list[Path]:
        """Drop ``name`` from :attr:`root`'s manifest and delete its checkpoint, training
        logs and cached scan (git history keeps them); returns the deleted files.

        Refused for the embedded default (``robustcheck scan`` needs it) and for an agent
        that a hardened agent in the zoo was fixed from (its Table 3 baseline): remove
        that first.
        """
        with self._locked():
            return self._remove(name)

    def _remove(self, name: str) -> list[Path]:
        root = self.root
        entries = read_manifest(root)
        if name not in entries:
            raise UsageError(
                f"{name!r} is not in the zoo {root}: `robustcheck zoo list` names them"
            )
        if name == DEFAULT_AGENT:
            raise UsageError(
                f"{name} is the embedded default of `robustcheck scan` and cannot be removed: "
                "replace it instead (`robustcheck zoo add FetchReach-v4/ddpg NEW.safetensors`)"
            )
        children = sorted(
            n for n, e in entries.items() if (e.get("parent") or {}).get("name") == name
        )
        if children:
            raise UsageError(
                f"{name} is the parent of {', '.join(children)}: remove "
                f"{'that' if len(children) == 1 else 'those'} first (`robustcheck zoo remove NAME`)"
            )
        entry = entries.pop(name)
        self._write(entries)
        ckpt = root / entry["file"]
        candidates = [ckpt, *(ckpt.with_name(ckpt.name + s) for s in (".log.csv", ".log.json"))]
        if any(e.get("file") == entry["file"] for e in entries.values()):
            candidates = []  # another entry names the same checkpoint: it stays
        removed = []
        for path in [*candidates, scan_path(name, root)]:
            if path.is_file():
                path.unlink()
                removed.append(path)
        return removed

    def add(
        self,
        name: str,
        checkpoint: str | Path,
        *,
        seeds: Sequence[int] = (0, 1, 2, 3, 4),
        episodes: int = 10,
        env_id: str | None = None,
        vecnormalize: str | Path | None = None,
    ) -> dict[str, Any]:
        """Measure a checkpoint's clean return (the paper's protocol: 5 seeds × 10
        episodes) and record it in :attr:`root`'s manifest with the commands that made it.

        A stable-baselines3 ``.zip`` inside the zoo directory is first converted (for
        ``env_id``, with its ``vecnormalize`` file if any) into a checkpoint beside it
        (``model.zip`` → ``model.safetensors``), which the entry names; the entry records
        the zip's sha256 and the ``robustcheck import`` command. An existing checkpoint of
        that name is reused if it is the conversion of the same files, else refused."""
        from robustcheck.evaluation import evaluate  # the zoo's only use of evaluation

        if not _NAME.fullmatch(name) or ".." in name:
            raise UsageError(
                f"zoo name {name!r}: write ENV/NAME (e.g. FetchReach-v4/ddpg-seed1: letters, "
                "digits and . _ + - on each side of one /)"
            )
        root = self.root
        path = Path(checkpoint)
        if not path.is_absolute() and not path.exists() and (root / path).exists():
            path = root / path  # relative to the zoo, as the manifest's commands write it
        path = path.resolve()
        try:
            rel = path.relative_to(root.resolve())
        except ValueError:
            raise UsageError(
                f"{checkpoint} is not inside the zoo directory {root}: copy it to "
                f"{root}/ENV/NAME.safetensors, or give your own zoo with --zoo DIR"
            ) from None
        converted = None
        if agents.is_sb3_zip(path):
            path, converted = self._import_zip(path, rel, env_id, vecnormalize)
            rel = path.relative_to(root.resolve())
        elif env_id is not None or vecnormalize is not None:
            raise UsageError(
                f"--env/--vecnormalize apply to stable-baselines3 zips only; {checkpoint} is a "
                "checkpoint that records its env"
            )
        agent, meta = load_agent_file(path)
        seeds = list(seeds)
        kwargs = meta.get("env_kwargs") or None  # (the env it was trained on, as scan makes it)
        clean = evaluate(agent, meta["env_id"], None, episodes=episodes, seeds=seeds,
                         env_kwargs=kwargs)  # fmt: skip
        recipe = (meta.get("dataset") or {}).get("recipe") or {}
        entry = {
            "file": str(rel),
            "env_id": meta["env_id"],
            "algo": meta["algo"],
            "seed": meta.get("train", {}).get("seed"),
            "sha256": meta["sha256"],
            "collect_command": recipe.get("command"),
            "train_command": meta.get("command"),
            "epochs": meta.get("epochs_done"),
            "critic": meta.get("critic"),
            "clean": {
                "mean": clean.mean,
                "std": clean.std,
                "success_rate": clean.success_rate,
                "seeds": seeds,
                "episodes": episodes,
                "command": add_command(name, rel, seeds, episodes, root),
            },
        }
        if meta.get("env_kwargs"):  # (the env it was trained and is evaluated on)
            entry["env_kwargs"] = meta["env_kwargs"]
        if converted is not None:
            entry["converted_from"] = converted
        if "fix" in meta:  # hardened by `robustcheck fix`: its command, and the parent's recipe
            parent = meta.get("parent") or {}
            entry["fix_command"] = entry.pop("train_command")
            entry["fix_status"] = meta["fix"].get("status")
            entry["parent"] = {k: parent.get(k) for k in ("name", "sha256", "algo")}
            parent_entry = read_manifest(root).get(str(parent.get("name")), {})
            entry["train_command"] = parent_entry.get("train_command")
        self.write_entry(name, entry)
        return entry

    def _import_zip(
        self, zip_path: Path, rel: Path, env_id: str | None, vecnormalize: str | Path | None
    ) -> tuple[Path, dict[str, Any]]:
        """Convert an SB3 zip in the zoo into the checkpoint beside it (see :meth:`add`)."""
        if env_id is None:
            raise UsageError(
                f"{rel} is a stable-baselines3 zip: pass --env ENV_ID (env_id=...) to convert it"
            )
        agent = agents.from_sb3(zip_path, env_id, vecnormalize=vecnormalize)
        out = zip_path.with_suffix(".safetensors")
        vn = agent.meta.get("vecnormalize") or {}
        converted = {
            "file": str(rel),
            "sha256": agent.meta["sha256"],
            "vecnormalize": vn.get("sha256"),
        }
        if out.exists():
            _, old = load_agent_file(out)
            src = old.get("source") or {}
            old_vn = (src.get("vecnormalize") or {}).get("sha256")
            if (src.get("sha256"), old_vn) != (converted["sha256"], converted["vecnormalize"]):
                raise UsageError(
                    f"{out} already exists and is not the conversion of {rel}: move it away, or "
                    "add that checkpoint itself"
                )
            return out, converted
        words = ["robustcheck", "import", str(rel), "--env", env_id]
        if vecnormalize is not None:
            words += ["--vecnormalize", str(vecnormalize)]
        words += ["--out", str(rel.with_suffix(".safetensors"))]
        agents.save(agent, out, env_id, meta={"command": shlex.join(words)})
        return out, converted


def _some(names: Iterable[str], most: int = 6) -> str:
    """A few names for an error message (``zoo list`` has them all).

    Example:
        >>> _some(["a", "b"]), _some([]), _some("abcdefgh", most=2)
        ('a, b', '(the zoo is empty)', 'a, b and 6 more')
    """
    names = list(names)
    if not names:
        return "(the zoo is empty)"
    more = f" and {len(names) - most} more" if len(names) > most else ""
    return ", ".join(names[:most]) + more


def load_agent(name_or_path: str | Path, zoo: Zoo | None = None) -> LoadedAgent:
    """Load a zoo agent (``"FetchReach-v4/ddpg"``) or a checkpoint path, with its metadata;
    ``zoo`` defaults to :meth:`Zoo.discover`.

    Example:
        >>> import robustcheck as rc
        >>> rc.load_agent("FetchReach-v4/ddpg").name
        'FetchReach-v4/ddpg'
    """
    return (zoo or Zoo.discover()).load(name_or_path)
