"""The zoo: manifest entries record how each agent was made, and load by name."""

from __future__ import annotations

import json
import os
import shlex
import shutil

import pytest

import robustcheck as rc
from robustcheck.checkpoint import load_agent_file, save_agent
from robustcheck.errors import UsageError
from robustcheck.results import planned
from robustcheck.zoo import CHECKOUT, PACKAGED, Zoo, read_manifest, scan_path

ZOO = Zoo.discover()


def manifest(root=None):
    return read_manifest(root or CHECKOUT)


def add_to_zoo(name, checkpoint, root, **kw):
    return Zoo(root).add(name, checkpoint, **kw)


@pytest.fixture
def tmp_zoo(tmp_path):
    shutil.copy(ZOO.resolve("FetchReach-v4/ddpg")[0], tmp_path / "ddpg.safetensors")
    return tmp_path


def test_add_records_commands_and_the_measured_return(tmp_zoo):
    entry = add_to_zoo(
        "FetchReach-v4/ddpg", tmp_zoo / "ddpg.safetensors", tmp_zoo, seeds=[0], episodes=2
    )
    assert entry["file"] == "ddpg.safetensors" and entry["algo"] == "ddpg"
    assert entry["train_command"].startswith("robustcheck train --env FetchReach-v4")
    assert entry["collect_command"].startswith("robustcheck collect --env FetchReach-v4")
    clean = rc.evaluate("FetchReach-v4/ddpg", "FetchReach-v4", None, episodes=2, seeds=[0])
    assert entry["clean"]["mean"] == clean.mean
    assert manifest(tmp_zoo)["FetchReach-v4/ddpg"] == entry


def test_a_zoo_agent_changed_since_zoo_add_is_refused_by_name_until_added_again(tmp_zoo):
    from robustcheck.errors import CheckpointError

    path = tmp_zoo / "ddpg.safetensors"
    zoo = Zoo(tmp_zoo)
    zoo.add("FetchReach-v4/ddpg", path, seeds=[0], episodes=1)
    agent, meta = load_agent_file(path)
    next(agent.parameters()).data.mul_(0.5)  # (trained again in place, say)
    save_agent(path, agent, {k: v for k, v in meta.items() if k not in ("path", "sha256")})
    with pytest.raises(CheckpointError, match=r"not the one its entry records.*zoo add"):
        zoo.load("FetchReach-v4/ddpg")
    assert zoo.load(path).sha256 != zoo.entries()["FetchReach-v4/ddpg"]["sha256"]  # (a path)
    zoo.add("FetchReach-v4/ddpg", path, seeds=[0], episodes=1)
    assert zoo.load("FetchReach-v4/ddpg").sha256 == zoo.entries()["FetchReach-v4/ddpg"]["sha256"]


def test_hardened_agents_record_the_fix_and_their_parent(tmp_zoo):
    parent = add_to_zoo(
        "FetchReach-v4/ddpg", tmp_zoo / "ddpg.safetensors", tmp_zoo, seeds=[0], episodes=1
    )
    agent, meta = load_agent_file(tmp_zoo / "ddpg.safetensors")
    meta = {k: v for k, v in meta.items() if k not in ("path", "sha256")}
    meta |= {
        "algo": "ddpg+scaa",
        "command": "robustcheck fix FetchReach-v4/ddpg --attack scr-pgd --min-return 25 --out x",
        "parent": {"name": "FetchReach-v4/ddpg", "sha256": parent["sha256"], "algo": "ddpg"},
        "fix": {"status": "fixed"},
    }
    save_agent(tmp_zoo / "hard.safetensors", agent, meta)
    entry = add_to_zoo("FetchReach-v4/ddpg+scaa", tmp_zoo / "hard.safetensors", tmp_zoo,
                       seeds=[0], episodes=1)  # fmt: skip
    assert entry["fix_command"].startswith("robustcheck fix FetchReach-v4/ddpg")
    assert entry["fix_status"] == "fixed"
    assert entry["parent"]["sha256"] == parent["sha256"]
    assert entry["train_command"] == parent["train_command"]  # how the parent was made


def test_the_recorded_add_command_runs_from_outside_the_zoo(tmp_zoo, monkeypatch, capsys):
    from robustcheck.cli import main

    entry = add_to_zoo("FetchReach-v4/ddpg", tmp_zoo / "ddpg.safetensors", tmp_zoo,
                       seeds=[0], episodes=1)  # fmt: skip
    monkeypatch.chdir(tmp_zoo.parent)  # the file is relative to the zoo, not to here
    argv = shlex.split(entry["clean"]["command"])[1:]  # as recorded: --episodes 1 --zoo DIR
    assert argv[-4:] == ["--episodes", "1", "--zoo", str(tmp_zoo)]
    assert main(argv) == 0, capsys.readouterr().err
    assert manifest(tmp_zoo)["FetchReach-v4/ddpg"]["file"] == "ddpg.safetensors"
    # a zoo given by a relative path is recorded absolute: the command runs from anywhere
    again = add_to_zoo("FetchReach-v4/ddpg", "ddpg.safetensors", tmp_zoo.name, seeds=[0],
                       episodes=1)  # fmt: skip
    assert shlex.split(again["clean"]["command"])[-1] == str(tmp_zoo.resolve())


def test_add_refuses_files_outside_the_zoo(tmp_zoo, tmp_path_factory):
    outside = tmp_path_factory.mktemp("elsewhere") / "a.safetensors"
    shutil.copy(tmp_zoo / "ddpg.safetensors", outside)
    with pytest.raises(UsageError, match="not inside the zoo directory"):
        add_to_zoo("x/y", outside, tmp_zoo, seeds=[0], episodes=1)


def test_the_planned_zoo_is_every_task_and_algorithm_and_the_papers_defended_pairs():
    p = planned(ZOO)
    assert len(p["plain"]) == 24 and "FetchSlide-v4/gofar-simsr" in p["plain"]
    assert len(p["defended"]) == 16 and "FetchPush-v4/ddpg+scaa" in p["defended"]


def test_zoo_list_and_show(capsys, tmp_path):
    from robustcheck.cli import main

    assert main(["zoo", "list", "--json", str(tmp_path / "z.json")]) == 0
    out = capsys.readouterr().out
    assert "FetchReach-v4/ddpg" in out and "29.92" in out  # the paper's clean return beside
    assert "FetchReach-v4-random-s0" in out  # the data it was trained on
    row = next(line for line in out.splitlines() if "FetchReach-v4/ddpg " in line)
    assert "of max" in out and "│ 31.8 " in row  # what its clean return is of
    plain = next(line for line in out.splitlines() if line.startswith("plain: "))
    have = sum(n in ZOO for n in planned(ZOO)["plain"])
    assert plain.startswith(f"plain: {have} of 24")  # how far the zoo is, what is missing
    assert "FetchReach-v4/ddpg" in json.loads((tmp_path / "z.json").read_text())
    assert main(["zoo", "show", "FetchReach-v4/ddpg"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["train_command"].startswith("robustcheck train") and shown["sha256"]
    assert main(["zoo", "show", "FetchReach-v4/nope"]) == 2
    assert "not in the zoo" in capsys.readouterr().err


def test_remove_drops_the_entry_and_its_files_and_refuses_what_others_need(tmp_zoo):
    from robustcheck.cli import main

    zoo = Zoo(tmp_zoo)
    zoo.add("FetchReach-v4/base", tmp_zoo / "ddpg.safetensors", seeds=[0], episodes=1)
    shutil.copy(tmp_zoo / "ddpg.safetensors", tmp_zoo / "child.safetensors")
    agent, meta = load_agent_file(tmp_zoo / "child.safetensors")
    meta = {k: v for k, v in meta.items() if k not in ("path", "sha256")}
    meta |= {"parent": {"name": "FetchReach-v4/base"}, "fix": {"status": "fixed"}}
    save_agent(tmp_zoo / "child.safetensors", agent, meta)
    zoo.add("FetchReach-v4/child", tmp_zoo / "child.safetensors", seeds=[0], episodes=1)
    (tmp_zoo / "child.safetensors.log.csv").write_text("epoch\n")
    scan_path("FetchReach-v4/child", tmp_zoo).parent.mkdir()
    scan_path("FetchReach-v4/child", tmp_zoo).write_text("{}")

    with pytest.raises(UsageError, match="parent of FetchReach-v4/child: remove that first"):
        zoo.remove("FetchReach-v4/base")
    assert main(["zoo", "remove", "FetchReach-v4/child", "--zoo", str(tmp_zoo)]) == 0
    assert set(manifest(tmp_zoo)) == {"FetchReach-v4/base"}
    assert sorted(p.name for p in tmp_zoo.rglob("*") if p.is_file()) == [
        "ddpg.safetensors", "manifest.json"
    ]  # fmt: skip
    # gone: a clear error
    assert main(["zoo", "remove", "FetchReach-v4/child", "--zoo", str(tmp_zoo)]) == 2
    # two names of one checkpoint: removing one keeps the file the other still names
    zoo.add("FetchReach-v4/alias", tmp_zoo / "ddpg.safetensors", seeds=[0], episodes=1)
    assert zoo.remove("FetchReach-v4/alias") == [] and (tmp_zoo / "ddpg.safetensors").exists()
    zoo.remove("FetchReach-v4/base")
    assert manifest(tmp_zoo) == {}
    for bad in ("../escape", "tiny", "FetchReach-v4/tiny ", "a/b/c"):
        with pytest.raises(UsageError, match="write ENV/NAME"):
            zoo.add(bad, tmp_zoo / "ddpg.safetensors", seeds=[0], episodes=1)


def test_the_real_zoos_default_agent_cannot_be_removed(capsys):
    from robustcheck.cli import main

    before = (CHECKOUT / "manifest.json").read_bytes()
    assert main(["zoo", "remove", "FetchReach-v4/ddpg"]) == 2
    assert "embedded default" in capsys.readouterr().err
    assert (CHECKOUT / "manifest.json").read_bytes() == before


def test_the_search_path_explicit_then_env_var_then_checkout_then_package(tmp_zoo):
    environ = {"ROBUSTCHECK_ZOO": f"{tmp_zoo / 'a'}{os.pathsep}{tmp_zoo / 'b'}"}
    # a misspelt zoo would fall through to another zoo's agent of the same name: refused
    with pytest.raises(UsageError, match=r"zoo directory .*a \(\$ROBUSTCHECK_ZOO\) does not"):
        Zoo.discover(tmp_zoo, environ=environ).load("FetchReach-v4/ddpg")
    typo = Zoo.discover(tmp_zoo / "typo")
    with pytest.raises(UsageError, match=r"\(--zoo\) does not exist"):
        "FetchReach-v4/ddpg" in typo  # noqa: B015 (a lookup by name)
    file = CHECKOUT / "FetchReach-v4" / "ddpg.safetensors"
    assert typo.load(file).env_id == "FetchReach-v4"  # a checkpoint file needs no zoo
    assert Zoo.discover(tmp_zoo / "new", create=True).root == tmp_zoo / "new"  # (zoo add)
    (tmp_zoo / "a").mkdir(), (tmp_zoo / "b").mkdir()
    zoo = Zoo.discover(tmp_zoo, environ=environ)
    assert [d.source for d in zoo.dirs] == [
        "explicit", "$ROBUSTCHECK_ZOO", "$ROBUSTCHECK_ZOO", "checkout", "package"
    ]  # fmt: skip
    assert environ == {"ROBUSTCHECK_ZOO": f"{tmp_zoo / 'a'}{os.pathsep}{tmp_zoo / 'b'}"}
    assert zoo.root == tmp_zoo  # writes go to the first writable directory
    zoo.add("FetchReach-v4/ddpg", tmp_zoo / "ddpg.safetensors", seeds=[0], episodes=1)
    assert zoo.source_of("FetchReach-v4/ddpg").source == "explicit"  # the first one wins
    assert zoo.source_of("FetchPush-v4/gofar").source == "checkout"
    only_package = Zoo([d for d in zoo.dirs if d.source == "package"])
    assert set(only_package.entries()) == {"FetchReach-v4/ddpg", "FetchReach-v4/gcsl"}
    with pytest.raises(UsageError, match=r"no writable zoo directory .*read-only"):
        only_package.remove("FetchReach-v4/gcsl")
    # a user of the wheel alone is told where the rest of the zoo is; a checkout's is not
    with pytest.raises(UsageError, match="full zoo is the repository's agents/"):
        only_package.load("FetchPush-v4/gofar")
    with pytest.raises(UsageError, match=r"nor a file: zoo agents are [^;]*$"):
        zoo.load("no/such-agent")
    with pytest.raises(UsageError, match=r"nor a file: did you mean 'FetchReach-v4/ddpg'\? zoo"):
        zoo.load("FetchReach-v4/dpg")  # (a typo: the closest name)


def test_the_packaged_agents_are_the_checkouts_own():
    """The wheel carries the default agents: the same files, the same manifest entries."""
    packaged = read_manifest(PACKAGED)
    assert "FetchReach-v4/ddpg" in packaged
    for name, entry in packaged.items():
        assert entry == manifest()[name], name
        assert (PACKAGED / entry["file"]).read_bytes() == (CHECKOUT / entry["file"]).read_bytes()


def test_a_corrupt_manifest_is_one_clear_error(tmp_path):
    (tmp_path / "manifest.json").write_text("{not json")
    with pytest.raises(UsageError, match="not valid JSON"):
        Zoo(tmp_path).entries()
    (tmp_path / "manifest.json").write_text("[]")
    with pytest.raises(UsageError, match='no "agents" object'):
        Zoo(tmp_path).entries()


def test_zoo_scripts_parse_and_retrain_a_recorded_recipe_with_replaced_flags():
    """Every ``agents/*.sh`` is valid bash, and ``agents/recorded_train.py`` (what the
    defended and multi-seed scripts train with) gives the manifest's own train command with
    only the flags asked for replaced or added."""
    import importlib.util
    import shlex
    import subprocess
    from pathlib import Path

    agents = Path(__file__).parents[1] / "agents"
    for script in sorted(agents.glob("*.sh")):
        subprocess.run(["bash", "-n", str(script)], check=True)
    spec = importlib.util.spec_from_file_location("recorded_train", agents / "recorded_train.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    name = "FetchReach-v4/ddpg"
    recorded = shlex.split(Zoo.discover().entries()[name]["train_command"])[2:]
    words = module.recorded_train(
        name, ["--seed", "1", "--out", "x.safetensors", "--patience", "5"]
    )
    assert (
        words[words.index("--seed") + 1] == "1"
        and words[words.index("--out") + 1] == "x.safetensors"
    )
    assert words[-2:] == ["--patience", "5"]  # not recorded: added
    rest = [w for i, w in enumerate(recorded) if w not in ("--seed", "--out")
            and (i == 0 or recorded[i - 1] not in ("--seed", "--out"))]  # fmt: skip
    assert all(w in words for w in rest)  # everything else as recorded
