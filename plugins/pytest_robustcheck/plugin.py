"""robustcheck's pytest plugin (entry point ``pytest11: robustcheck``).

Light at import: only :mod:`robustcheck.options` (no torch, no MuJoCo) is imported here;
the fixtures import the heavy parts when a test first uses them.

* options ``--robustcheck-*`` and ini keys ``robustcheck_*`` from the one option list the
  CLI shares; precedence: command line > ``ROBUSTCHECK_*`` env var > ini > profile >
  marker > default;
* fixtures ``goal_env`` (``fetch_env``), ``gcrl_agent``, ``robustness``;
* marker ``@pytest.mark.robustness(episodes=..., seeds=..., min_return=...)``;
* every evaluation travels with its test report (``user_properties``), so the terminal
  summary, the ``--robustcheck-report`` JSON and junit-xml are the same under xdist;
* hypothesis profiles ``robustcheck`` and ``robustcheck-fast`` registered at start-up
  (``--hypothesis-profile robustcheck`` works with nothing imported first);
* a report-header line: robustcheck, torch, mujoco and gymnasium-robotics versions (read
  from the installed metadata: nothing imported) and the zoo search path.
"""

from __future__ import annotations

import functools
import getpass
import importlib.util
import json
import os
import re
import tempfile
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from numbers import Integral
from pathlib import Path
from typing import Any

import pytest

from robustcheck.options import EVAL_OPTIONS, Option, option

# Plain `assert`s inside robustcheck's assertion helpers get pytest's detailed messages.
pytest.register_assert_rewrite("robustcheck.assertions")

PROPERTY = "robustcheck"
FAST_PROFILE = {"episodes": 2, "seeds": [0]}
"""``--robustcheck-profile fast``: quick local runs (a smoke test, not a measurement)."""


@dataclass
class _State:
    records: list[dict[str, Any]] = field(default_factory=list)
    failed: list[dict[str, str]] = field(default_factory=list)
    agents: dict[tuple[str, ...], Any] = field(default_factory=dict)
    clean: dict[tuple, Any] = field(default_factory=dict)


STATE = pytest.StashKey[_State]()


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("robustcheck", "adversarial robustness of goal-conditioned agents")
    for opt in EVAL_OPTIONS:
        group.addoption(
            f"--robustcheck-{opt.name}",
            dest=f"robustcheck_{opt.dest}",
            default=None,
            help=f"{opt.help} (env ROBUSTCHECK_{opt.dest.upper()}, ini robustcheck_{opt.dest}; "
            f"default {opt.shown_default or 'none'})",
        )
        parser.addini(f"robustcheck_{opt.dest}", opt.help, default=None)
    group.addoption(
        "--robustcheck-report",
        dest="robustcheck_report",
        default=None,
        metavar="PATH",
        help="write every robustness evaluation of the run to this JSON file",
    )
    parser.addini("robustcheck_report", "JSON report path", default=None)
    group.addoption(
        "--robustcheck-profile",
        dest="robustcheck_profile",
        default=None,
        choices=["default", "fast"],
        help="'fast': 2 episodes, seed 0 — quick local runs",
    )
    parser.addini("robustcheck_profile", "'fast' for quick local runs", default=None)


@pytest.hookimpl(tryfirst=True)
def pytest_configure(config: pytest.Config) -> None:
    # before hypothesis' own pytest_configure loads --hypothesis-profile
    if importlib.util.find_spec("hypothesis") is not None:
        from robustcheck.profiles import register_profiles

        register_profiles()
    config.addinivalue_line(
        "markers",
        f"{MARKER}: per-test defaults for robustcheck evaluations (command line, env vars "
        "and ini win)",
    )
    for opt in EVAL_OPTIONS:  # a bad value is one usage error now, not one per test
        _setting(config, opt, None)
    device = str(_setting(config, option("device"), None))
    if device != "cpu":  # (torch is imported here only to check a device asked for)
        from robustcheck.errors import UsageError
        from robustcheck.evaluation import check_device

        try:
            check_device(device, _given(config, option("device"))[1])
        except UsageError as e:
            raise pytest.UsageError(f"robustcheck: {e}") from None
    for path, source in given_zoos(config):  # (at start: robustcheck.zoo is heavier)
        if not Path(path).is_dir():
            from robustcheck.errors import missing_zoo

            raise pytest.UsageError(f"robustcheck: {missing_zoo(path, source)}")
    report = report_path(config)
    if report and report.is_dir():
        raise pytest.UsageError(
            f"robustcheck: the report {report} is a directory: give a file, e.g. "
            f"{report / 'robustcheck-report.json'}"
        )
    if report:  # (before the run, not after it; no directory made)
        from robustcheck.errors import UsageError
        from robustcheck.paths import check_writable

        try:
            check_writable(report, "--robustcheck-report")
        except UsageError as e:
            raise pytest.UsageError(f"robustcheck: {e}") from None
    config.stash[STATE] = _State()
    config.pluginmanager.register(_Collector(config), "robustcheck-collector")


def report_path(config: pytest.Config) -> Path | None:
    """Where the JSON report goes: ``--robustcheck-report`` as given (from the working
    directory), or the ini's ``robustcheck_report`` relative to the ini file, as pytest
    reads ini paths (so ``cd sub && pytest ..`` writes it where CI looks for it)."""
    given = config.getoption("robustcheck_report")
    if given:
        return Path(given)
    ini = config.getini("robustcheck_report")
    if not ini:
        return None
    base = config.inipath.parent if config.inipath is not None else config.rootpath
    return base / ini if not Path(ini).is_absolute() else Path(ini)


def _given(config: pytest.Config, opt: Option) -> tuple[Any, str]:
    """The run's own value of ``opt`` (command line > env var > ini; ``None``: not given)
    and where it came from, as messages name it."""
    raw = config.getoption(f"robustcheck_{opt.dest}")
    if raw is not None:
        return raw, f"--robustcheck-{opt.name}"
    env = f"ROBUSTCHECK_{opt.dest.upper()}"
    # ($ROBUSTCHECK_ZOO is the zoo search path, several directories: given_zoos reads it,
    # as Zoo.discover does, and it is no one --robustcheck-zoo value)
    if os.environ.get(env) and opt.dest != "zoo":
        return os.environ[env], env
    return config.getini(f"robustcheck_{opt.dest}") or None, f"ini robustcheck_{opt.dest}"


def _setting(config: pytest.Config, opt: Option, marker: pytest.Mark | None) -> Any:
    """CLI > env var > ini > profile > marker > default, parsed with the option's type
    (``--robustcheck-profile fast`` is asked for on this run, so it beats a test's marker)."""
    raw, source = _given(config, opt)
    if raw is None:
        profile = config.getoption("robustcheck_profile") or config.getini("robustcheck_profile")
        if profile == "fast" and opt.dest in FAST_PROFILE:
            return FAST_PROFILE[opt.dest]
    if raw is None and marker is not None and opt.dest in marker.kwargs:
        return _marker_value(opt, marker.kwargs[opt.dest])
    if raw is None:
        return opt.default
    try:
        return opt.type(raw) if isinstance(raw, str) else raw
    except (TypeError, ValueError) as e:
        raise pytest.UsageError(
            f"robustcheck: bad value {raw!r} for {source}: {e} ({opt.help})"
        ) from None


MARKER = (
    "robustness(episodes=None, seeds=None, min_return=None, workers=None, device=None, zoo=None)"
)
"""The marker's signature, as ``--markers`` lists it and its usage errors quote."""


def _marker_value(opt: Option, value: Any) -> Any:
    """A marker argument parsed as the option's text would be (``seeds="0-4"``,
    ``seeds=[0, 1]``, ``range(5)`` or ``3``; ``episodes=2``), or a ``ValueError`` for a
    value of another type (``episodes=2.7`` is not cut to 2, ``seeds="10"`` not split in
    two, a boolean is no count)."""
    many = opt.dest == "seeds" and isinstance(value, Iterable) and not isinstance(value, str)
    items = list(value) if many else [os.fspath(value) if isinstance(value, os.PathLike) else value]
    if not items or not all(
        isinstance(v, str) or (isinstance(v, Integral) and not isinstance(v, bool)) for v in items
    ):
        raise ValueError(f"{value!r} ({opt.help})")
    return opt.type(",".join(str(int(v)) if isinstance(v, Integral) else v for v in items))


def check_marker(mark: pytest.Mark, nodeid: str) -> None:
    """A ``robustness`` marker's arguments, checked before the run (an unknown name, a
    positional argument or a value of the wrong type would otherwise run the defaults)."""
    where = f"robustcheck: {nodeid}: @pytest.mark.{MARKER}"
    if mark.args:
        raise pytest.UsageError(f"{where} takes keyword arguments only, got {mark.args!r}")
    known = {o.dest: o for o in EVAL_OPTIONS}
    for key, value in mark.kwargs.items():
        if key == "min_return":
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                raise pytest.UsageError(f"{where}: min_return must be a number, got {value!r}")
        elif key not in known:
            raise pytest.UsageError(f"{where}: no argument {key!r}")
        else:
            try:
                parsed = _marker_value(known[key], value)
            except (TypeError, ValueError) as e:
                raise pytest.UsageError(f"{where}: bad value for {key}: {e}") from None
            _check_place(key, parsed, where)


def _check_place(key: str, value: Any, where: str) -> None:
    """A marker's ``zoo`` must be a directory and its ``device`` one this torch can use,
    at collection as the same options are at start-up (torch is imported only for a
    device other than the CPU)."""
    from robustcheck.errors import UsageError

    if key == "zoo" and value and not Path(str(value)).is_dir():
        raise pytest.UsageError(f"{where}: zoo {value} is not a directory: give a zoo directory")
    if key == "device" and str(value) != "cpu":
        from robustcheck.evaluation import check_device

        try:
            check_device(str(value), "the marker's device")
        except UsageError as e:
            raise pytest.UsageError(f"{where}: {e}") from None


def pytest_collection_modifyitems(
    session: pytest.Session, config: pytest.Config, items: list[pytest.Item]
) -> None:
    for item in items:
        for mark in item.iter_markers("robustness"):
            check_marker(mark, item.nodeid)


def _user_errors(method: Any) -> Any:
    """A fixture method whose usage errors (a bad env id, spec, threshold) fail the test at
    the test's own line with their one-line message, not inside robustcheck's frames."""

    @functools.wraps(method)
    def wrapped(*args: Any, **kwargs: Any) -> Any:
        __tracebackhide__ = True
        from robustcheck.errors import CheckpointError, UsageError

        try:
            return method(*args, **kwargs)
        except (UsageError, CheckpointError) as e:
            raise type(e)(str(e)) from None  # (the message names the problem and the fix)

    return wrapped


class Robustness:
    """The ``robustness`` fixture: evaluate, assert, and record for the report."""

    def __init__(self, request: pytest.FixtureRequest):
        self._request = request
        self._config = request.config
        self._marker = request.node.get_closest_marker("robustness")
        self.settings = {o.dest: _setting(self._config, o, self._marker) for o in EVAL_OPTIONS}

    @property
    def episodes(self) -> int:
        return int(self.settings["episodes"])

    @property
    def seeds(self) -> list[int]:
        return list(self.settings["seeds"])

    @_user_errors
    def evaluate(
        self,
        agent: Any,
        env_id: str | None = None,
        attack: Any = None,
        *,
        min_return: float | None = None,
        max_drop: float | None = None,
        min_success: float | None = None,
        clean: Any = None,
        episodes: int | None = None,
        seeds: list[int] | None = None,
        env_kwargs: dict[str, Any] | None = None,
    ) -> Any:
        """Evaluate (and with a requirement, assert); every call lands in the report.
        ``env_id`` is any goal env id (made with ``env_kwargs``), a factory or an env.

        The requirements are :func:`robustcheck.assert_robust`'s: ``min_return``,
        ``max_drop`` (the fractional drop from ``clean``, evaluated here under the same
        protocol when not given) and ``min_success``. The report records ``max_drop`` as
        the return threshold it means (``(1 − max_drop) × clean``), which
        ``robustcheck fix --from-report`` hardens for."""
        __tracebackhide__ = True
        from robustcheck.agent import LoadedAgent
        from robustcheck.assertions import (
            RobustnessError,
            assert_robust,
            check_fraction,
            check_max_drop,
            check_results,
            check_threshold,
            return_threshold,
        )
        from robustcheck.errors import UsageError
        from robustcheck.evaluation import evaluate

        if clean is not None:  # (before the evaluation, not after it)
            check_results(clean=clean)
        if isinstance(agent, (str, Path)):  # a zoo name, a checkpoint or an SB3 zip (env_id)
            agent = _load(self._config, str(agent), self.settings["zoo"], env_id)
        agent = LoadedAgent.of(agent)
        env_id = env_id or agent.env_id
        if env_id is None:
            raise UsageError("robustness.evaluate: pass env_id for agents without metadata")
        env_kwargs = agent.env_kwargs_on(env_id, env_kwargs)  # (its own env: as trained)
        if min_return is None and self._marker is not None:
            min_return = self._marker.kwargs.get("min_return")
        check_max_drop(max_drop)  # (before any evaluation)
        check_fraction(min_success, "min_success")
        if min_return is not None:  # checked against this env's attainable maximum
            from robustcheck.envs import goal_task

            task = goal_task(env_id, env_kwargs)
            min_return = check_threshold(min_return, task.max_return, task.horizon)
        kw: dict[str, Any] = dict(
            episodes=self.episodes if episodes is None else episodes,
            seeds=self.seeds if seeds is None else seeds,
            workers=int(self.settings["workers"]) or None,
            device=str(self.settings["device"]),
        )
        if env_kwargs:
            kw["env_kwargs"] = env_kwargs
        t0 = time.perf_counter()
        result = evaluate(agent, env_id, attack, **kw)
        if max_drop is not None and clean is None:
            clean = self.clean(agent, env_id, **kw)
        threshold = return_threshold(min_return, max_drop, clean)  # (what the report records)
        passed: bool | None = None
        error: RobustnessError | None = None
        if min_return is not None or max_drop is not None or min_success is not None:
            try:
                assert_robust(result, min_return, clean=clean, max_drop=max_drop,
                              min_success=min_success)  # fmt: skip
                passed = True
            except RobustnessError as e:
                passed, error = False, e
        _record(self._request.node, result, threshold, passed, time.perf_counter() - t0,
                min_success, max_drop)  # fmt: skip
        if error is not None:
            clean = clean if clean is not None else self.clean(agent, env_id, **kw)
            from robustcheck.assertions import clean_note, format_table

            head = str(error).split("\n", 1)[0]
            note = clean_note(clean, threshold)
            if note and note not in head and "without attack" not in head:
                head += f"; {note}"
            raise RobustnessError(
                head + "\n" + format_table(result, threshold, clean),
                result,
                float(threshold or 0),
            )
        return result

    @_user_errors
    def assert_robust(
        self,
        agent: Any,
        env_id: str | None,
        attack: Any,
        min_return: float | None = None,
        *,
        max_drop: float | None = None,
        min_success: float | None = None,
        clean: Any = None,
        episodes: int | None = None,
        seeds: list[int] | None = None,
        env_kwargs: dict[str, Any] | None = None,
    ) -> Any:
        """``evaluate`` with a requirement (``min_return``, ``max_drop``, ``min_success``:
        :func:`robustcheck.assert_robust`'s): fails the test with the table if not met."""
        __tracebackhide__ = True
        from robustcheck.errors import UsageError

        marked = self._marker is not None and self._marker.kwargs.get("min_return") is not None
        if min_return is None and max_drop is None and min_success is None and not marked:
            raise UsageError(
                "give a requirement: min_return=, max_drop= or min_success= (or the marker's "
                "min_return)"
            )
        return self.evaluate(
            agent, env_id, attack, min_return=min_return, max_drop=max_drop,
            min_success=min_success, clean=clean, episodes=episodes, seeds=seeds,
            env_kwargs=env_kwargs,
        )  # fmt: skip

    @_user_errors
    def assert_certified(
        self,
        agent: Any,
        env_id: str | None = None,
        *,
        eps: float,
        max_action_change: float,
        target: str = "state",
        space: str = "norm",
        eps_goal: float | None = None,
        statistic: str = "max",
        method: str = "crown",
        episodes: int | None = None,
        seeds: list[int] | None = None,
        env_kwargs: dict[str, Any] | None = None,
    ) -> Any:
        """Fail unless the certified bound on ``‖π(x̃) − π(x)‖∞`` over the ε-ball of the
        agent's clean test states (:func:`robustcheck.assertions.assert_certified`) is at
        most ``max_action_change``; the certification lands in the report like every
        evaluation (``kind: "certified"``)."""
        __tracebackhide__ = True
        from robustcheck.agent import LoadedAgent
        from robustcheck.assertions import CertificationError, check_action_change, check_certified
        from robustcheck.errors import UsageError
        from robustcheck.scan import certify, check_statistic

        check_statistic(statistic)  # (before the certification, not after it)
        if isinstance(agent, (str, Path)):
            agent = _load(self._config, str(agent), self.settings["zoo"], env_id)
        agent = LoadedAgent.of(agent)
        env_id = env_id or agent.env_id
        if env_id is None:
            raise UsageError("robustness.assert_certified: pass env_id for this agent")
        thr = check_action_change(max_action_change)
        t0 = time.perf_counter()
        cert = certify(
            agent, env_id, eps, target=target, space=space, eps_goal=eps_goal,
            episodes=self.episodes if episodes is None else episodes,
            seeds=self.seeds if seeds is None else seeds, method=method,
            env_kwargs=env_kwargs,
        )  # fmt: skip
        error: CertificationError | None = None
        try:
            check_certified(cert, thr, statistic=statistic)
        except CertificationError as e:
            error = e
        record = {
            "test": self._request.node.nodeid,
            **cert.report_record(thr, statistic),
            "passed": error is None,
            "seconds": round(time.perf_counter() - t0, 3),
        }
        self._request.node.user_properties.append((PROPERTY, json.dumps(record)))
        if error is not None:
            raise error
        return cert

    def clean(self, agent: Any, env_id: str, **kw: Any) -> Any:
        """The clean result for contrast (cached per agent, env and protocol)."""
        from robustcheck.evaluation import evaluate

        state = self._config.stash[STATE]
        key = (id(getattr(agent, "agent", agent)), str(env_id), kw["episodes"], tuple(kw["seeds"]),
               kw["device"], json.dumps(kw.get("env_kwargs"), sort_keys=True))  # fmt: skip
        if key not in state.clean:
            state.clean[key] = evaluate(agent, env_id, None, **kw)
            # a contrast for the failure table, not one of the test's evaluations
            self._request.node.stash.setdefault(RECORDED, set()).add(id(state.clean[key]))
        return state.clean[key]


RECORDED = pytest.StashKey[set]()
"""Per test item: ids of the results already in its report records (or left out)."""


def _absolute(path: str | None) -> str | None:
    return os.path.abspath(path) if path else path


def _record(
    item: pytest.Item,
    result: Any,
    min_return: float | None,
    passed: bool | None,
    secs: float,
    min_success: float | None = None,
    max_drop: float | None = None,
) -> None:
    """One evaluation as a report record on the test item (it travels with the test
    report, so the summary and the JSON are the same under xdist)."""
    item.stash.setdefault(RECORDED, set()).add(id(result))
    vn = result.vecnormalize
    record = {
        "test": item.nodeid,
        "agent": result.agent,
        # absolute: a later CI step runs `fix --from-report` from another directory
        "agent_path": _absolute(result.agent_path),
        "agent_sha256": result.agent_sha256,
        # (an SB3 zip's: `fix --from-report` loads it too)
        "vecnormalize": {**vn, "path": _absolute(vn.get("path"))} if vn else vn,
        "env_id": result.env_id,
        "env_kwargs": result.env_kwargs,  # (what `fix --from-report` re-makes the env with)
        "horizon": result.horizon,
        "attack": result.attack,
        "ensemble": result.ensemble,
        "space": result.space,
        "stats_source": result.stats_source,
        "seeds": result.seeds,
        "episodes": result.episodes,
        "returns": result.returns.tolist(),
        "final_success": result.final_success.tolist(),
        "mean": result.mean,
        "std": result.std,
        "ci95": list(result.ci()),
        "min_return": min_return,
        "min_success": min_success,
        "max_drop": max_drop,  # (min_return is the threshold it means, with the given one)
        "passed": passed,
        "seconds": round(secs, 3),
        "critic": result.critic,
    }
    item.user_properties.append((PROPERTY, json.dumps(record)))


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_call(item: pytest.Item) -> Any:
    """Evaluations a test makes without the fixture (``rc.evaluate``, a radius search, a
    hypothesis search) are recorded too, without a threshold."""
    from robustcheck.observe import observe

    seen: list[Any] = []
    with observe(seen.append):
        yield
    recorded = item.stash.get(RECORDED, set())
    for result in seen:
        if id(result) not in recorded:
            _record(item, result, None, None, result.wall_s)


def _load(
    config: pytest.Config,
    name: str,
    zoo_dir: str | None,
    env_id: str | None = None,
    vecnormalize: str | None = None,
) -> Any:
    """Load an agent (a :class:`~robustcheck.agent.LoadedAgent`) once per process through
    :func:`robustcheck.api.resolve_agent`: a zoo name (``--robustcheck-zoo`` first, then
    the default search path), a checkpoint, or an SB3 zip converted for ``env_id``; a
    file lock keeps xdist workers from racing. A bad name or file fails the test with its
    one-line message at the test's own line (not robustcheck's loading code)."""
    __tracebackhide__ = True
    state = config.stash[STATE]
    key = (name, zoo_dir or "", env_id or "", vecnormalize or "")
    if key not in state.agents:
        from filelock import FileLock

        from robustcheck.api import resolve_agent
        from robustcheck.errors import CheckpointError, UsageError
        from robustcheck.zoo import Zoo

        with FileLock(str(lock_path(config))):
            zoo = Zoo.discover(zoo_dir or None)
            try:
                state.agents[key] = resolve_agent(name, zoo, env_id, vecnormalize=vecnormalize)
            except (UsageError, CheckpointError) as e:
                raise type(e)(str(e)) from None  # (the message names the problem and fix)
    return state.agents[key]


def lock_path(config: pytest.Config | None = None) -> Path:
    """The file lock xdist workers of one user share while loading agents:
    ``<tmp>/robustcheck-<user>/agent-load.lock`` (a directory of that user's own, mode
    0700; another user's runs never contend for it). Should that directory belong to
    someone else, the lock moves into the run's pytest cache directory."""
    try:
        user = getpass.getuser()
    except Exception:  # no login name (a container without passwd entry): the uid
        user = str(os.getuid()) if hasattr(os, "getuid") else "user"
    folder = Path(tempfile.gettempdir()) / ("robustcheck-" + re.sub(r"[^A-Za-z0-9_.-]", "_", user))
    try:
        folder.mkdir(mode=0o700, exist_ok=True)
        owned = not hasattr(os, "getuid") or folder.stat().st_uid == os.getuid()
    except OSError:
        owned = False
    if not owned and config is not None and getattr(config, "cache", None) is not None:
        folder = Path(config.cache.mkdir("robustcheck"))
    return folder / "agent-load.lock"


def _version(dist: str) -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(dist)
    except PackageNotFoundError:
        return "not installed"


def given_zoos(config: pytest.Config) -> list[tuple[str, str]]:
    """The zoo directories the run names (``--robustcheck-zoo`` or its env var or ini key,
    then ``$ROBUSTCHECK_ZOO``'s), with where each came from."""
    explicit = _setting(config, option("zoo"), None)
    dirs = [(str(explicit), "explicit")] if explicit else []
    for part in os.environ.get("ROBUSTCHECK_ZOO", "").split(os.pathsep):
        if part.strip():
            dirs.append((part, "$ROBUSTCHECK_ZOO"))
    return dirs


def zoo_search_path(config: pytest.Config) -> list[str]:
    """The zoo directories agents are looked up in, in order (as
    :meth:`robustcheck.zoo.Zoo.discover` finds them), without importing the zoo."""
    import robustcheck

    dirs = [f"{path} [{source}]" for path, source in given_zoos(config)]
    pkg = Path(robustcheck.__file__).resolve().parent
    if (pkg.parent / "agents" / "manifest.json").exists():
        dirs.append(f"{pkg.parent / 'agents'} [checkout]")
    dirs.append(f"{pkg / '_agents'} [package]")
    return dirs


def pytest_report_header(config: pytest.Config) -> list[str]:
    """``robustcheck 0.2.0 (torch …, mujoco …, gymnasium-robotics …); zoo: …``."""
    from robustcheck import __version__

    versions = ", ".join(
        f"{d} {_version(d)}" for d in ("torch", "mujoco", "gymnasium-robotics", "minari")
    )
    return [f"robustcheck {__version__} ({versions}); zoo: {', '.join(zoo_search_path(config))}"]


@pytest.fixture
def robustness(request: pytest.FixtureRequest) -> Robustness:
    """Evaluate agents under attack; every evaluation is recorded for the run's report.

    Example::

        def test_reach_resists_scr(robustness):
            robustness.assert_robust("FetchReach-v4/ddpg", "FetchReach-v4",
                                     "scr-pgd(eps=0.05, target=state, neg=-s-g)", min_return=25)
    """
    return Robustness(request)


@pytest.fixture
def gcrl_agent(request: pytest.FixtureRequest) -> Any:
    """Factory: ``gcrl_agent("FetchReach-v4/ddpg")``, ``gcrl_agent("path.safetensors")``
    or ``gcrl_agent("model.zip", env_id="FetchReach-v4", vecnormalize=None)`` (an SB3 zip,
    converted) → a :class:`~robustcheck.agent.LoadedAgent`, loaded once per session (and
    per xdist worker); its path and sha256 go into the report."""
    zoo = _setting(request.config, option("zoo"), request.node.get_closest_marker("robustness"))

    def load(name: str, env_id: str | None = None, vecnormalize: str | None = None) -> Any:
        vn = None if vecnormalize is None else str(vecnormalize)
        return _load(request.config, str(name), str(zoo) if zoo else None, env_id, vn)

    return load


@pytest.fixture
def fetch_env() -> Any:
    """Factory: ``fetch_env("FetchPush-v4", seed=0)`` → a reset, seeded bare Fetch env
    (any goal env id works: :func:`goal_env`)."""
    yield from _env_factory()


@pytest.fixture
def goal_env() -> Any:
    """Factory: ``goal_env("PointMaze_UMaze-v3", seed=0, continuing_task=False)`` → a
    reset, seeded bare goal env made with those kwargs (closed after the test)."""
    yield from _env_factory()


def _env_factory() -> Any:
    made: list[Any] = []

    def make(env_id: str, seed: int = 0, **env_kwargs: Any) -> Any:
        from robustcheck.envs import make_env
        from robustcheck.options import check_count

        seed = check_count(seed, "seed", low=0)  # (before the env is made)
        env = make_env(env_id, env_kwargs=env_kwargs or None)
        env.reset(seed=seed)
        made.append(env)
        return env

    yield make
    for env in made:
        env.close()


def _why(report: pytest.TestReport | pytest.CollectReport) -> str:
    """A failed test's (or module's) one-line reason: its exception's first line."""
    crash = getattr(report.longrepr, "reprcrash", None)
    text = getattr(crash, "message", None) or str(report.longrepr or "failed")
    line = (text.strip().splitlines() or ["failed"])[0]
    return line if len(line) <= 200 else line[:199] + "…"


def _records(terminalreporter: Any) -> list[dict[str, Any]]:
    return terminalreporter.config.stash[STATE].records


class _Collector:  # (the hooks below are pytest's)
    """Gathers evaluation records from test reports — on the xdist controller the reports
    arrive from the workers with their ``user_properties``, so serial and parallel runs
    see the same records."""

    def __init__(self, config: pytest.Config):
        self.config = config

    def pytest_runtest_logreport(self, report: pytest.TestReport) -> None:
        known = hasattr(report, "wasxfail")  # an xfail test: its failures are expected
        if report.failed and not known:  # (setup, call or teardown)
            # every failed test, so the fixer can tell one that failed before (or without)
            # an evaluation from a run with nothing to fix
            self.config.stash[STATE].failed.append({"test": report.nodeid, "why": _why(report)})
        if report.when != "call":
            return
        for name, value in report.user_properties:
            if name == PROPERTY:
                record = json.loads(str(value))
                record["expected_failure"] = known
                self.config.stash[STATE].records.append(record)

    def pytest_collectreport(self, report: pytest.CollectReport) -> None:
        if report.failed:  # a test module that does not import: its tests never ran
            where = report.nodeid or "collection"
            self.config.stash[STATE].failed.append({"test": where, "why": _why(report)})


def pytest_terminal_summary(terminalreporter: Any, exitstatus: int, config: pytest.Config) -> None:
    if hasattr(config, "workerinput"):
        return
    records = sorted(_records(terminalreporter), key=lambda r: (r["test"], r["attack"]))
    report = report_path(config)
    path = str(report) if report else None
    failed_tests = config.stash[STATE].failed
    if not records:
        if path:  # asked for: an empty report says the run evaluated nothing (all errored)
            _write_report(path, records, failed_tests)
            terminalreporter.write_line(f"robustcheck report: {path} (no evaluations)")
        return
    tr = terminalreporter
    tr.section("robustcheck")
    w_test = min(max(len(r["test"]) for r in records), 64)
    w_agent = min(max(len(r["agent"]) for r in records), 28)
    w_attack = min(max(len(r["attack"]) for r in records), 52)
    head = (
        f"{'test':<{w_test}} {'agent':<{w_agent}} {'attack':<{w_attack}} {'return':>13} "
        f"{'min':>6} {'':>4} {'s':>6}"
    )
    tr.write_line(head)
    for r in records:
        verdict = {True: "ok", False: "FAIL", None: "-"}[r["passed"]]
        known = r["passed"] is False and r.get("expected_failure")
        verdict = "xfail" if known else verdict
        thr = "" if r["min_return"] is None else f"{r['min_return']:.4g}"
        tr.write_line(
            f"{_cut(r['test'], w_test):<{w_test}} {_cut(r['agent'], w_agent):<{w_agent}} "
            f"{_cut(r['attack'], w_attack):<{w_attack}} "
            f"{r['mean']:6.2f} ± {r['std']:4.2f} {thr:>6} {verdict:>4} {r['seconds']:6.1f}",
            red=r["passed"] is False and not known,
            yellow=bool(known),
            green=r["passed"] is True,
        )
    if path:
        _write_report(path, records, failed_tests)
        tr.write_line(f"robustcheck report: {path}")
    # (certified bounds are not returns: `fix --from-report` leaves them out, so the hint does)
    fixable = [r for r in records if r.get("kind") != "certified"]
    failed = sum(r["passed"] is False and not r.get("expected_failure") for r in fixable)
    known = sum(r["passed"] is False and bool(r.get("expected_failure")) for r in fixable)
    if failed:
        how = (
            f"robustcheck fix --from-report {path}"
            if path
            else "rerun with --robustcheck-report report.json, then "
            "robustcheck fix --from-report report.json"
        )
        tr.write_line(f"{failed} robustness requirement(s) failed; to harden those agents: {how}")
    if known:
        how = (
            f"robustcheck fix --from-report {path} --include-xfail"
            if path
            else "with --robustcheck-report report.json, robustcheck fix --from-report "
            "report.json --include-xfail"
        )
        tr.write_line(
            f"{known} known failure(s) in xfail tests (not counted; {how} hardens them too)"
        )


def _write_report(
    path: str, records: list[dict[str, Any]], failed_tests: list[dict[str, str]]
) -> None:
    """The JSON report, written whole (a reader never sees half of it), with an ordinary
    file's mode (the umask's, not a temp file's 0600): every evaluation, and every failed
    test with its one-line reason (``failed_tests``)."""
    from robustcheck.checkpoint import atomic_write_bytes

    doc = json.dumps({"version": 1, "evaluations": records, "failed_tests": failed_tests}, indent=1)
    atomic_write_bytes(Path(path), doc.encode())


def _cut(text: str, n: int) -> str:
    """Shorten from the left: the end of a test id (the test's name) matters most."""
    return text if len(text) <= n else "…" + text[len(text) - n + 1 :]
