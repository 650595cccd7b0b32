"""pytest and hypothesis conventions: profiles registered by the plugin, the report
header, a per-user lock, and the attack parameter names users know from other tools."""

from __future__ import annotations

import os
import subprocess
import sys
from importlib.metadata import version

import pytest

from robustcheck.attacks import parse
from robustcheck.attacks.spec import KEY_ALIASES, catalogue
from robustcheck.errors import UsageError

pytest_plugins = ["pytester"]

PROBE = """
import sys
from hypothesis import settings

def test_profile_is_loaded_and_nothing_heavy_is_imported():
    assert settings.get_current_profile_name() == "robustcheck"
    assert settings().max_examples == 12 and settings().deadline is None
    heavy = [m for m in ("torch", "mujoco", "gymnasium") if m in sys.modules]
    assert not heavy, heavy
"""


def test_hypothesis_profile_option_works_with_nothing_imported(tmp_path):
    """``--hypothesis-profile robustcheck`` needs no ``import robustcheck.strategies``; the
    plugin stays light (no torch) through start-up and the report header."""
    (tmp_path / "test_probe.py").write_text(PROBE)
    env = {k: v for k, v in os.environ.items() if k != "PYTEST_ADDOPTS"}
    out = subprocess.run(
        [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-p", "no:xdist",
         "--hypothesis-profile", "robustcheck", "test_probe.py"],
        cwd=tmp_path, capture_output=True, text=True, timeout=120, env=env,
    )  # fmt: skip
    assert out.returncode == 0, out.stdout + out.stderr
    header = next(line for line in out.stdout.splitlines() if line.startswith("robustcheck "))
    for dist in ("torch", "mujoco", "gymnasium-robotics"):
        assert f"{dist} {version(dist)}" in header
    assert "zoo: " in header and "[package]" in header


def test_report_header_names_an_explicit_zoo(pytester):
    pytester.makepyfile("def test_x():\n    pass\n")
    result = pytester.runpytest("--robustcheck-zoo", str(pytester.path), "-p", "no:xdist")
    result.stdout.fnmatch_lines([f"robustcheck *; zoo: {pytester.path} ?explicit?, *"])
    # a misspelt zoo would fall through to another zoo's agent of the same name
    result = pytester.runpytest("--robustcheck-zoo", "/somewhere/zoo", "-p", "no:xdist")
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    assert "zoo directory /somewhere/zoo (explicit) does not exist" in result.stderr.str()


def test_the_agent_load_lock_is_per_user():
    from pytest_robustcheck.plugin import lock_path

    path = lock_path()
    assert path == lock_path() and path.name == "agent-load.lock"
    assert path.parent.name.startswith("robustcheck-") and path.parent.name != "robustcheck-"
    st = path.parent.stat()
    assert st.st_uid == os.getuid() and (st.st_mode & 0o077) == 0


SCR = "scr-pgd(eps=0.1, target=state, neg=-s-g"


@pytest.mark.parametrize(
    "spec, canonical",
    [
        ("scr-pgd(eps=0.1, alpha=0.02)", f"{SCR}, step=0.02)"),
        ("sa-pgd(eps=0.1, eps_step=0.03, max_iter=5)",
         "sa-pgd(eps=0.1, target=state, steps=5, step=0.03)"),
        ("scr-pgd(eps=0.1, eps_iter=0.02, nb_iter=20)", f"{SCR}, steps=20, step=0.02)"),
        ("scr-pgd(eps=0.1, eps-step=0.02)", f"{SCR}, step=0.02)"),
    ],
)  # fmt: skip
def test_step_size_aliases_of_other_tools_are_accepted(spec, canonical):
    assert str(parse(spec)) == canonical
    assert parse(canonical) == parse(spec)


def test_alias_misuse_is_one_clear_error():
    with pytest.raises(UsageError, match="sets step twice"):
        parse("scr-pgd(step=0.01, alpha=0.02)")
    with pytest.raises(UsageError, match="has no parameter 'alpha'"):
        parse("uniform(eps=0.1, alpha=0.02)")
    # the typing slips the message names, not as a bad number
    with pytest.raises(UsageError, match="holds two keys: separate them by ','"):
        parse("scr-pgd(eps=0.1 neg=s-g)")
    with pytest.raises(UsageError, match="unbalanced parentheses"):
        parse("scr-pgd(eps=0.1))")


def test_specs_that_would_run_something_else_are_refused():
    # FGSM with steps is PGD under another name; a report must say what ran
    with pytest.raises(UsageError, match=r"takes one step.*write sa-pgd\(steps=5\)"):
        parse("sa-fgsm(steps=5)")
    with pytest.raises(UsageError, match=r"write scr-pgd\(steps=3\)"):
        parse("scr-fgsm(eps=0.1, steps=3)")
    assert parse("sa-fgsm(steps=1)") == parse("sa-fgsm")
    # the clean evaluation perturbs nothing: its ε would be a silent no-op
    with pytest.raises(UsageError, match="takes no parameters: write none"):
        parse("none(eps=0.1)")
    assert str(parse("clean()")) == "none"


def test_choice_values_are_case_insensitive():
    a = parse("scr-pgd(eps=0.1, Target=State, neg=-S-G, Space=NORM, update=Sign)")
    assert a == parse("scr-pgd(eps=0.1, target=state, neg=-s-g)")
    with pytest.raises(UsageError, match="target must be one of"):
        parse("sa-pgd(target=States)")


def test_aliases_are_documented_in_the_catalogue(capsys):
    from robustcheck.cli import main

    scr = next(k for k in catalogue() if k.name == "scr-pgd")
    step = next(key for key in scr.keys if key.name == "step")
    assert set(step.aliases) == {a for a, k in KEY_ALIASES.items() if k == "step"}
    assert main(["attacks"]) == 0
    out = capsys.readouterr().out
    assert "alpha" in out and "eps_step" in out
