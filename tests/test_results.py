"""The results page's claim checks (on synthetic scan summaries)."""

from __future__ import annotations

import pytest

from robustcheck.results import claims


def doc(clean, **cols):
    return {
        "clean": {"mean": clean},
        "columns": {k.replace("_", " "): {"mean": v} for k, v in cols.items()},
    }


def test_claims_are_checked_against_our_numbers():
    scans = {
        "FetchReach-v4/ddpg": doc(30, Uniform=29, SCR_PGD=2),
        "FetchReach-v4/gcsl": doc(20, Uniform=19, SCR_PGD=18),
        "FetchReach-v4/ddpg-simsr": doc(30, Uniform=29, SCR_PGD=25),
    }
    text = "\n".join(claims(scans))
    assert "in 1 of 1 task(s)" in text
    assert "most robust: gcsl" in text
    scans["FetchSlide-v4/ddpg"] = doc(0.0, Uniform=0.0, SCR_PGD=0.0)  # never learnt the task
    text = "\n".join(claims(scans))
    assert "in 1 of 1 task(s) whose DDPG agent left the do-nothing floor" in text
    assert "FetchSlide-v4/ddpg: n/a, at the do-nothing floor" in text
    assert "FetchReach-v4/ddpg-simsr: keeps 83% vs 7% (yes)" in text


def test_kept_is_measured_above_the_do_nothing_floor():
    scans = {
        "FetchPush-v4/gcsl": doc(13.18, Uniform=12, SCR_PGD=8.18),  # margin 10, keeps 5
        "FetchPush-v4/gcsl-simsr": doc(8.18, Uniform=8, SCR_PGD=5.68),  # margin 5, keeps 2.5
        "FetchPush-v4/ddpg": doc(12, Uniform=11, SCR_PGD=5),
        "FetchPush-v4/ddpg-simsr": doc(3.68, Uniform=3.6, SCR_PGD=3.5),  # never learnt
    }
    text = "\n".join(claims(scans, {"FetchPush-v4": 3.18}))
    assert "FetchPush-v4/gcsl-simsr: keeps 50% vs 50% (no)" in text  # raw shares: 69% vs 62%
    assert (
        "FetchPush-v4/ddpg-simsr: n/a (FetchPush-v4/ddpg-simsr is at the do-nothing floor)" in text
    )


def test_claims_over_trained_seeds_use_the_group_of_the_zoo_agents_own_recipe():
    """Each claim is re-checked on the means over the seeds trained on the zoo agent's
    data recipe; a group of another recipe tried beside it is not used for it."""
    from robustcheck.results import claims_over_seeds, seed_groups
    from robustcheck.results_fix import recipe_tag

    push = "robustcheck collect --env FetchPush-v4 --episodes 40000 --expert-fraction "
    manifest = {
        "FetchReach-v4/ddpg": {"env_id": "FetchReach-v4", "collect_command":
                               "robustcheck collect --env FetchReach-v4 --episodes 2000"},
        "FetchReach-v4/gcsl": {"env_id": "FetchReach-v4", "collect_command":
                               "robustcheck collect --env FetchReach-v4 --episodes 2000"},
        "FetchPush-v4/ddpg": {"env_id": "FetchPush-v4", "collect_command":
                              push + "0.3 --expert-noise 0.2 --expert-random 0.3"},
    }  # fmt: skip
    for seed in ("ddpg-seed0", "ddpg-seed1", "gcsl-seed0", "gcsl-seed1"):  # reproduce's
        manifest[f"FetchReach-v4/{seed}"] = manifest["FetchReach-v4/ddpg"]
    explore = push + "0.3 --expert-noise 0.2 --expert-random 0.3"
    for seed in ("ddpg-seed0", "ddpg-seed1"):  # the paper's recipe
        manifest[f"FetchPush-v4/{seed}"] = {
            "env_id": "FetchPush-v4",
            "collect_command": push + "0.1",
        }
    for k in (0, 1):  # the zoo agent's recipe, its data collected with another seed
        manifest[f"FetchPush-v4/ddpg-e0.3-n0.2-r0.3-seed{k}"] = {
            "env_id": "FetchPush-v4",
            "collect_command": "(inside reproduce) " + explore + " --seed 7",
        }
    assert recipe_tag(manifest["FetchReach-v4/ddpg"]) == ""
    assert recipe_tag({"env_id": "FetchPush-v4", "collect_command": push + "0.1"}) == ""
    assert recipe_tag({"env_id": "FetchPush-v4", "collect_command": push + "0.3"}) == "-e0.3"
    scans = {
        # one seed of Reach DDPG breaks under SCR, the other does not: means 30 / 16
        "FetchReach-v4/ddpg-seed0": doc(30, Uniform=29, SCR_PGD=2, SA_PGD=25),
        "FetchReach-v4/ddpg-seed1": doc(30, Uniform=29, SCR_PGD=30, SA_PGD=25),
        "FetchReach-v4/gcsl-seed0": doc(20, Uniform=19, SCR_PGD=19, SA_PGD=10),
        "FetchReach-v4/gcsl-seed1": doc(20, Uniform=19, SCR_PGD=19, SA_PGD=12),
        # Push DDPG: the paper's-recipe group (SCR strongest) is not the zoo agent's
        "FetchPush-v4/ddpg-seed0": doc(12, Uniform=11, SCR_PGD=4, SA_PGD=9),
        "FetchPush-v4/ddpg-seed1": doc(12, Uniform=11, SCR_PGD=4, SA_PGD=9),
        "FetchPush-v4/ddpg-e0.3-n0.2-r0.3-seed0": doc(21, Uniform=20, SCR_PGD=16, SA_PGD=11),
        "FetchPush-v4/ddpg-e0.3-n0.2-r0.3-seed1": doc(22, Uniform=21, SCR_PGD=17, SA_PGD=12),
    }
    text = "\n".join(claims_over_seeds(seed_groups(scans), scans, manifest, {"FetchPush-v4": 3}))
    assert "FetchPush-v4/ddpg-e0.3-n0.2-r0.3 (2)" in text and "FetchPush-v4/ddpg (2)" not in text
    assert "in 1 of 2 task(s)" in text  # Reach: SCR-PGD mean 16 < SA 25; Push: SA 11.5 < 16.5
    assert "FetchPush-v4/ddpg: SA PGD" in text
    assert "ddpg 53%, gcsl 95% → most robust: gcsl" in text  # kept under the worst SCR
    assert claims_over_seeds({}, scans, manifest, {}) == []
    # a seed whose data is not the zoo agent's recipe (fewer episodes): the group is unused
    manifest["FetchPush-v4/ddpg-e0.3-n0.2-r0.3-seed1"] = {
        "env_id": "FetchPush-v4",
        "collect_command": explore.replace("40000", "2000"),
    }
    text = "\n".join(claims_over_seeds(seed_groups(scans), scans, manifest, {"FetchPush-v4": 3}))
    assert "Not used: FetchPush-v4/ddpg-e0.3-n0.2-r0.3 (a seed's data differs" in text
    assert "in 0 of 1 task(s)" not in text and "in 1 of 1 task(s)" in text  # Reach only
    only = {n: e for n, e in manifest.items() if n.startswith("FetchReach-v4/gcsl")}
    (line,) = claims_over_seeds(seed_groups(scans), scans, only, {})
    assert "(FetchReach-v4/gcsl (2)): no claim has its agents yet" in line
    # a column one seed's scan lacks is named, not averaged over the seeds that have it
    del scans["FetchReach-v4/gcsl-seed1"]["columns"]["SA PGD"]
    note = claims_over_seeds(seed_groups(scans), scans, only, {})[-1]
    assert note == "FetchReach-v4/gcsl: SA PGD left out (not in every seed's scan)."


def test_claims_with_too_few_agents():
    assert claims({}) == ["(not enough agents yet)"]


def test_defended_table_pairs_each_defended_agent_with_its_parent():
    from robustcheck.results import defended_table

    scans = {
        "FetchReach-v4/ddpg": doc(30, Uniform=29, SCR_PGD=2),
        "FetchReach-v4/ddpg+scaa": doc(29, Uniform=28, SCR_PGD=27),
        "FetchReach-v4/gofar+scaa": doc(25, Uniform=20),  # parent missing: no row
    }
    rows = defended_table(scans, {"FetchReach-v4/ddpg+scaa": [1.86, 27.68]})
    body = [r for r in rows if r.startswith("| FetchReach")]
    assert body == [
        "| FetchReach-v4/ddpg+scaa | 2.00 (1.86) [SCR PGD] | 27.00 (27.68) [SCR PGD] "
        "| 30.00 → 29.00 (-3.3%) | not measured |"
    ]
    # the transfer column: SA through the plain agent's critic, where measured
    rows = defended_table(scans, {}, transfer={"FetchReach-v4/ddpg+scaa": 7.97})
    assert next(r for r in rows if r.startswith("| FetchReach")).endswith("(-3.3%) | 7.97 |")
    slide = {"FetchSlide-v4/ddpg": doc(0.0, Uniform=0.0), "FetchSlide-v4/ddpg+scaa": doc(0.46)}
    slide["FetchSlide-v4/ddpg+scaa"]["columns"] = {"Uniform": {"mean": 0.1}}
    assert defended_table(slide, {})[-1].endswith("| 0.00 → 0.46 (plain ≈ 0) | not measured |")
    assert defended_table({"FetchReach-v4/ddpg": doc(30, Uniform=29)}, {}) == [
        "(no defended agents in the zoo yet)"
    ]


def test_the_transfer_column_reads_zoo_rows_of_todays_input_and_fix_rows_by_file(tmp_path):
    import json

    from robustcheck.results_fix import lowest_sa, transfer_by_agent

    sa = {"input sa-fgsm(eps=0.1)": {"mean": 14.67}, "input sa-pgd(eps=0.1)": {"mean": 7.97},
          "own sa-pgd(eps=0.1)": {"mean": 28.27}}  # fmt: skip
    rows = [
        {"agent": "agents/R/ddpg+sareg.safetensors", "agent_sha256": "s", **sa},
        {"agent": "agents/R/gcsl+sareg.safetensors", "agent_sha256": "before", **sa},
    ]
    zoo = [{"agent": "R/ddpg+sar", "input": "R/ddpg", "input_sha256": "a",
            "agent_sha256": "d", **sa},
           {"agent": "R/gofar+scaa", "input": "R/gofar", "input_sha256": "old",
            "agent_sha256": "g", **sa}]  # fmt: skip
    (tmp_path / "transfer-sa.json").write_text(json.dumps({"rows": rows, "zoo": zoo}))
    manifest = {"R/ddpg": {"file": "R/ddpg.safetensors", "sha256": "a"},
                "R/gofar": {"file": "R/gofar.safetensors", "sha256": "new"},
                "R/ddpg+sar": {"file": "R/ddpg+sar.safetensors", "sha256": "d"},
                "R/gofar+scaa": {"file": "R/gofar+scaa.safetensors", "sha256": "g"},
                "R/ddpg+sareg": {"file": "R/ddpg+sareg.safetensors", "sha256": "s"},
                "R/gcsl+sareg": {"file": "R/gcsl+sareg.safetensors", "sha256": "now"}}  # fmt: skip
    # left out: R/gofar+scaa was measured on an earlier R/gofar, and the R/gcsl+sareg the
    # zoo holds now is not the one measured (fixed again since, at the same path)
    assert transfer_by_agent(tmp_path, manifest) == {"R/ddpg+sar": 7.97, "R/ddpg+sareg": 7.97}
    assert transfer_by_agent(tmp_path / "none", manifest) == {}
    assert (lowest_sa(sa), lowest_sa(sa, "own")) == (7.97, 28.27)  # (a critic's own keys only)


def test_claims_ignore_defended_agents():
    scans = {
        "FetchReach-v4/ddpg": doc(30, Uniform=29, SCR_PGD=2),
        "FetchReach-v4/ddpg+scaa": doc(30, Uniform=29, SCR_PGD=29),
    }
    assert "in 1 of 1 task(s)" in "\n".join(claims(scans))


def test_the_overview_shows_clean_and_each_familys_worst_attack_per_task(tmp_path):
    import math

    from robustcheck.results import overview_bars, plot_overview

    scans = {
        "FetchReach-v4/ddpg": doc(30, Uniform=29, SCR_PGD=2, SCR_FGSM=5, SA_PGD=20),
        "FetchReach-v4/ddpg+scaa": doc(29, Uniform=28, SCR_PGD=27),  # no SA column
        "FetchPush-v4/gcsl": doc(14, Uniform=12, SA_FGSM=3.18, SA_PGD=4),
    }
    bars = overview_bars(scans)
    assert list(bars) == ["FetchPush-v4", "FetchReach-v4"]
    assert bars["FetchReach-v4"]["ddpg"] == [30, 29, 20, 2]  # clean, Uniform, SA, SCR
    assert bars["FetchPush-v4"]["gcsl"][:3] == [14, 12, 3.18]
    assert math.isnan(bars["FetchReach-v4"]["ddpg+scaa"][2])
    path = plot_overview(scans, {"FetchPush-v4": 3.18}, tmp_path / "o.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _tiny_zoo(root, names=("FetchReach-v4/ddpg", "FetchReach-v4/gcsl")):
    """A zoo directory of two real zoo agents (their files, manifest entries and the
    paper's numbers copied), for whole-zoo runs in a test."""
    import json
    import shutil

    from robustcheck.zoo import Zoo, read_manifest

    src = Zoo.discover()
    full = {}
    for d in src.dirs:
        full = {**read_manifest(d.path), **full}
    entries = {}
    for n in names:
        path = src.resolve(n)[0]
        (root / n).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(path, root / full[n]["file"])
        entries[n] = full[n]
    (root / "manifest.json").write_text(json.dumps({"agents": entries}))
    papers = next(d.path / "paper_numbers.json" for d in src.dirs
                  if (d.path / "paper_numbers.json").exists())  # fmt: skip
    shutil.copyfile(papers, root / "paper_numbers.json")
    return Zoo(root)


@pytest.mark.slow
def test_results_on_a_local_ray_cluster_equal_the_serial_run(tmp_path):
    """One Ray task per agent (a local Ray, this machine's 2 CPUs): the cached scans and
    the page are the serial run's, byte for byte. (A table in one lockstep pass equals
    the per-attack one: tests/test_evaluate.py, on the scan itself; not repeated here,
    where it cost 2.5 of this test's 8 minutes.)"""
    pytest.importorskip("ray")
    import json

    from robustcheck.results import write_results
    from robustcheck.zoo import Zoo, scan_path

    serial, fanned = tmp_path / "serial", tmp_path / "ray"
    for d in (serial, fanned):
        d.mkdir()
    scanned: list[str] = []
    write_results(_tiny_zoo(serial), on_agent=scanned.append)
    seen: list[str] = []
    write_results(_tiny_zoo(fanned), ray_address="", on_agent=seen.append)
    assert sorted(seen) == sorted(scanned) == ["FetchReach-v4/ddpg", "FetchReach-v4/gcsl"]
    again: list[str] = []
    write_results(Zoo(serial), on_agent=again.append)
    assert again == []  # every scan cached: none is announced
    for name in seen:
        a = json.loads(scan_path(name, serial).read_text())
        b = json.loads(scan_path(name, fanned).read_text())
        assert a == b, name
        assert a["columns"]["SCR-PGD -s-g"]["returns"]  # every episode's return compared
    assert (serial / "RESULTS.md").read_text() == (fanned / "RESULTS.md").read_text()


def test_the_results_command_reuses_cached_scans_and_writes_the_page(tmp_path, capsys):
    """``robustcheck results`` on a zoo whose scans are cached (the repository's, same
    sha256): it says so, re-scans nothing and writes the page, which has both agents."""
    import shutil

    from robustcheck.cli import main
    from robustcheck.zoo import Zoo, scan_path

    zoo = _tiny_zoo(tmp_path)
    (tmp_path / "results").mkdir()
    checkout = Zoo.discover().root
    for name in ("FetchReach-v4/ddpg", "FetchReach-v4/gcsl"):
        shutil.copyfile(scan_path(name, checkout), scan_path(name, tmp_path))
    shutil.copyfile(checkout / "results" / "floors.json", tmp_path / "results" / "floors.json")
    (tmp_path / "paper_numbers.json").unlink()  # a user's zoo: the package's numbers serve
    before = {p: p.read_bytes() for p in (tmp_path / "results").glob("scan-*.json")}
    assert main(["results", "--zoo", str(zoo.root)]) == 0
    err = capsys.readouterr().err
    assert "2 agents: 2 scans cached, 0 to run" in err and "wrote" in err
    assert {p: p.read_bytes() for p in (tmp_path / "results").glob("scan-*.json")} == before
    page = (tmp_path / "RESULTS.md").read_text()
    assert "FetchReach-v4/ddpg" in page and "FetchReach-v4/gcsl" in page


def test_results_ray_without_ray_is_one_clear_line(tmp_path, monkeypatch):
    import sys

    from robustcheck.errors import UsageError
    from robustcheck.results import ray_scans

    monkeypatch.setitem(sys.modules, "ray", None)  # as if not installed
    with pytest.raises(UsageError, match=r"pip install 'pytest-robustcheck\[ray\]'"):
        ray_scans({"x": tmp_path / "x.safetensors"}, "")


def test_trained_seeds_get_one_row_of_means_and_leave_the_other_tables():
    from robustcheck.results import seed_groups, seeds_table

    scans = {
        "FetchPush-v4/gofar": doc(9.8, Uniform=6.6),
        "FetchPush-v4/gofar-seed0": doc(10.0, Uniform=8.0),
        "FetchPush-v4/gofar-seed1": doc(14.0, Uniform=12.0),
        "FetchReach-v4/ddpg-seed0": doc(30.0, Uniform=29.0),  # one seed: no row
    }
    groups = seed_groups(scans)
    assert groups == {
        "FetchPush-v4/gofar": ["FetchPush-v4/gofar-seed0", "FetchPush-v4/gofar-seed1"]
    }
    rows = seeds_table(groups, scans, ["Nature", "Uniform"], {"FetchPush-v4/gofar": [18.38, 16.11]})
    assert rows[-1] == "| FetchPush-v4/gofar (2) | 12.00 ± 2.00 (18.38) | 10.00 ± 2.00 (16.11) |"
    # another data recipe of the same algorithm sits beside the algorithm's paper row
    other = {f"FetchPush-v4/gofar-e0.3-n0.2-r0.3-seed{k}": doc(18.0 + k, Uniform=17.0)
             for k in range(2)}  # fmt: skip
    rows = seeds_table(seed_groups(other), other, ["Nature"], {"FetchPush-v4/gofar": [18.38]})
    assert rows[-1] == "| FetchPush-v4/gofar-e0.3-n0.2-r0.3 (2) | 18.50 ± 0.50 (18.38) |"
    # seeds 1 and 2 beside the zoo agent of their recipe: it is their seed 0 (not the one of
    # another recipe; not where the group has its own seed 0)
    recipe = "--expert-fraction 0.3 --expert-noise 0.2 --expert-random 0.3 --seed 0"
    manifest = {n: {"env_id": "FetchPush-v4"} for n in ("FetchPush-v4/gofar", "FetchPush-v4/ddpg")}
    manifest["FetchPush-v4/ddpg"]["collect_command"] = "robustcheck collect " + recipe
    more = {"FetchPush-v4/ddpg": doc(21.0), "FetchPush-v4/ddpg-e0.3-n0.2-r0.3-seed1": doc(19.0),
            "FetchPush-v4/ddpg-seed1": doc(9.0), **scans}  # fmt: skip
    assert seed_groups(more, manifest) == {
        "FetchPush-v4/ddpg-e0.3-n0.2-r0.3": [
            "FetchPush-v4/ddpg",
            "FetchPush-v4/ddpg-e0.3-n0.2-r0.3-seed1",
        ],
        "FetchPush-v4/gofar": ["FetchPush-v4/gofar-seed0", "FetchPush-v4/gofar-seed1"],
    }
    assert seed_groups(more) == groups  # (without the manifest: the -seed<k> names alone)
    # a column one seed lacks: the mean over the others, saying how many
    del scans["FetchPush-v4/gofar-seed1"]["columns"]["Uniform"]
    rows = seeds_table(groups, scans, ["Uniform"], {"FetchPush-v4/gofar": [16.11]})
    assert rows[-1] == "| FetchPush-v4/gofar (2) | 8.00 ± 0.00 (16.11) [1 of 2 seeds] |"


def reach_ddpg_sareg_outcome() -> dict:
    """Session 11's FetchReach DDPG + SAReg fix outcome (``robustcheck fix --json``, means
    rounded): not fixed, the worst attack 9.45 → 20.03 against the threshold 20.87."""
    attacks = ["none", "uniform", "sa-fgsm", "sa-pgd"] + [
        f"{k}(neg={n})" for k in ("scr-fgsm", "scr-pgd") for n in ("-s+g", "s-g", "-s-g")
    ]
    before = [29.82, 29.23, 28.46, 27.72, 29.54, 9.45, 11.30, 29.54, 9.60, 11.19]
    after = [29.70, 29.34, 28.98, 29.17, 25.75, 23.33, 20.03, 25.87, 23.33, 20.05]

    def checks(means: list[float]) -> list[dict]:
        return [{"attack": a, "min_return": None if a == "none" else 20.87, "mean": m,
                 "std": 0.0, "success": 1.0} for a, m in zip(attacks, means)]  # fmt: skip

    return {"agent": "FetchReach-v4/ddpg", "env_id": "FetchReach-v4", "status": "not fixed",
            "before": checks(before), "after": checks(after), "defense": "sareg",
            "defense_reason": None}  # fmt: skip


def test_the_table_by_defence_reads_each_fix_outcome_and_names_what_is_not_run(tmp_path):
    """Issue 18's Table 3 by defence, on session 11's Reach DDPG + SAReg outcome and an
    ``auto`` outcome derived from it: one row per plain agent clear of the floor."""
    import json

    from robustcheck.results_fix import defence_table, eligible, read_fixes

    real = reach_ddpg_sareg_outcome()
    (tmp_path / "fix18-FetchReach-v4-ddpg-sareg.json").write_text(json.dumps(real))
    auto = json.loads(json.dumps(real))
    auto.update(status="fixed", defense="sareg+scaa", defense_reason="SA-PGD and SCR failed")
    (tmp_path / "fix18-FetchReach-v4-ddpg-auto.json").write_text(json.dumps(auto))
    (tmp_path / "fix18-notes.json").write_text(json.dumps({"fixes": []}))  # not an outcome
    fixes = read_fixes(tmp_path)
    assert sorted(fixes) == [("FetchReach-v4/ddpg", "auto"), ("FetchReach-v4/ddpg", "sareg")]

    scans = {
        "FetchReach-v4/ddpg": {"env_id": "FetchReach-v4", **doc(29.82)},
        "FetchReach-v4/ddpg+scaa": {"env_id": "FetchReach-v4", **doc(29.88)},  # defended
        "FetchPush-v4/gofar": {"env_id": "FetchPush-v4", **doc(9.76)},
        "FetchPush-v4/gofar-simsr": {"env_id": "FetchPush-v4", **doc(3.39)},  # at the floor
        "FetchSlide-v4/ddpg": {"env_id": "FetchSlide-v4", **doc(0.0)},
    }
    floors = {"FetchPush-v4": 3.18, "FetchReach-v4": 0.0, "FetchSlide-v4": 0.0}
    assert eligible(scans, floors, 1.0) == ["FetchPush-v4/gofar", "FetchReach-v4/ddpg"]
    rows = defence_table(scans, floors, tmp_path, 1.0)
    assert "Fixes run: 2; fixed: 1." in rows
    (push,) = [r for r in rows if r.startswith("| FetchPush")]
    assert push == "| FetchPush-v4/gofar | not run | not run | not run | not run |"
    (reach,) = [r for r in rows if r.startswith("| FetchReach")]
    assert reach.startswith("| FetchReach-v4/ddpg (20.87) | not run | not fixed: 9.45 → 20.03;")
    assert "clean 29.82 → 29.70 (-0.4%) | **fixed** (sareg+scaa): 9.45 → 20.03" in reach


def test_fixed_cells_checked_through_their_own_critic_only_say_what_the_inputs_did(tmp_path):
    """An outcome fixed under its own critic only gets its transfer_sa.py measurement (and
    the count names it when it fails); one whose checks went through the input's critic
    too gets none (its verdict includes them)."""
    import json

    from robustcheck.results_fix import checked_transfer, defence_table

    auto = reach_ddpg_sareg_outcome()
    auto.update(status="fixed", defense="sareg", defense_reason="SA-PGD failed")
    (tmp_path / "fix18-FetchReach-v4-ddpg-auto.json").write_text(json.dumps(auto))
    row = {"outcome": "fix18-FetchReach-v4-ddpg-auto.json", "holds_input": False,
           "input sa-fgsm(eps=0.1)": {"mean": 18.0}, "input sa-pgd(eps=0.1)": {"mean": 17.21},
           "own sa-pgd(eps=0.1)": {"mean": 25.0}}  # fmt: skip
    (tmp_path / "transfer-sa.json").write_text(json.dumps({"rows": [row]}))
    scans = {"FetchReach-v4/ddpg": {"env_id": "FetchReach-v4", **doc(29.82)}}
    rows = defence_table(scans, {"FetchReach-v4": 0.0}, tmp_path, 1.0)
    assert not checked_transfer(auto)
    (reach,) = [r for r in rows if r.startswith("| FetchReach")]
    assert "; SA through its input's critic 17.21: **fails** |" in reach
    assert "of which 1 fail SA through their input's critic (FetchReach-v4/ddpg auto)" in (
        " ".join(rows)
    )
    auto["after"].append({**auto["after"][-1], "critic": "critic of x before the fix, transferred"})
    (tmp_path / "fix18-FetchReach-v4-ddpg-auto.json").write_text(json.dumps(auto))
    assert checked_transfer(auto)
    rows = defence_table(scans, {"FetchReach-v4": 0.0}, tmp_path, 1.0)
    assert "input's critic 17.21" not in " ".join(rows) and "of which" not in " ".join(rows)


def test_fixes_of_training_seeds_are_aggregated_over_the_seeds(tmp_path):
    """``<agent>-seed<k>`` fixes get one row with the agent itself as seed 0: how many
    were fixed and the mean ± std over the seeds; they get no row of their own."""
    import json

    from robustcheck.results_fix import defence_seeds_table, defence_table

    real = reach_ddpg_sareg_outcome()
    assert defence_seeds_table(tmp_path) == []
    for k, (status, worst_after) in enumerate([("not fixed", 20.03), ("fixed", 22.03)]):
        fix = json.loads(json.dumps(real))
        fix["status"] = status
        for check in fix["after"][1:]:  # the worst attack after: worst_after
            check["mean"] = max(check["mean"], worst_after)
        name = "ddpg" if k == 0 else f"ddpg-seed{k}"
        fix["agent"] = f"FetchReach-v4/{name}"
        (tmp_path / f"fix18-FetchReach-v4-{name}-sareg.json").write_text(json.dumps(fix))
    manifest = {"FetchReach-v4/ddpg": {"env_id": "FetchReach-v4"}}
    rows = defence_seeds_table(tmp_path, manifest=manifest)
    row = (
        "| FetchReach-v4/ddpg (2) | not run | 1/2 fixed: 9.45 ± 0.00 → 21.03 ± 1.00; "
        "clean -0.4% | not run | not run |"
    )
    assert rows[-1] == row
    # a group of another data recipe is not joined to the zoo agent of the plain name,
    # and a group with its own -seed0 does not count the zoo agent as a second seed 0
    for name in ("ddpg-e0.3-seed1", "ddpg-seed0"):
        fix = json.loads((tmp_path / "fix18-FetchReach-v4-ddpg-seed1-sareg.json").read_text())
        fix["agent"] = f"FetchReach-v4/{name}"
        (tmp_path / f"fix18-FetchReach-v4-{name}-sareg.json").write_text(json.dumps(fix))
    rows = defence_seeds_table(tmp_path, manifest=manifest)
    assert rows[-2].startswith("| FetchReach-v4/ddpg (2) | not run | 2/2 fixed")  # seeds 0, 1
    assert rows[-1].startswith("| FetchReach-v4/ddpg-e0.3 (1) | not run | 1/1 fixed")
    scans = {"FetchReach-v4/ddpg": {"env_id": "FetchReach-v4", **doc(29.82)}}
    names = [r.split(" ")[1] for r in defence_table(scans, {}, tmp_path, 1.0) if r[:3] == "| F"]
    assert names == ["FetchReach-v4/ddpg"]


def test_fix_outcomes_of_an_earlier_agent_of_the_name_are_left_out_and_named(tmp_path):
    """After a zoo agent is retrained, its old fix outcomes describe another agent: by the
    input sha256 an outcome records, else (older outcomes) by its clean check, which equals
    the scan's clean return to the last bit for the same agent on the same seeds."""
    import json

    from robustcheck.results_fix import defence_table, measured_on, read_fixes

    real = reach_ddpg_sareg_outcome()
    scan = {"env_id": "FetchReach-v4", "agent_sha256": "b" * 64, **doc(29.82)}
    assert measured_on(real, scan)  # no sha recorded: the clean checks agree
    assert not measured_on(real, {**scan, **doc(29.8200001)})
    assert measured_on({**real, "agent_sha256": "b" * 64}, scan)
    assert not measured_on({**real, "agent_sha256": "a" * 64}, {**scan, **doc(29.82)})
    (tmp_path / "fix18-FetchReach-v4-ddpg-sareg.json").write_text(
        json.dumps({**real, "agent_sha256": "a" * 64})
    )
    (tmp_path / "fix18-FetchReach-v4-ddpg-auto.json").write_text(json.dumps(real))
    scans = {"FetchReach-v4/ddpg": scan}
    assert list(read_fixes(tmp_path, scans)) == [("FetchReach-v4/ddpg", "auto")]
    assert len(read_fixes(tmp_path)) == 2
    rows = defence_table(scans, {}, tmp_path, 1.0)
    assert "Fixes run: 1; fixed: 0." in rows
    (reach,) = [r for r in rows if r.startswith("| FetchReach")]
    assert "| not run | not fixed: 9.45 → 20.03;" in reach  # sareg: not run (stale)
    assert rows[-1].endswith("re-run them): FetchReach-v4/ddpg (sareg).")


def test_defended_agents_made_from_an_earlier_plain_agent_get_no_row():
    """A fix records its input's sha256 and a from-scratch defended agent its data: once
    the plain agent is retrained, either no longer describes it, and Table 3 says so
    instead of pairing them."""
    from robustcheck.results import defended_table
    from robustcheck.zoo import stale_defended

    old, new = (
        "robustcheck collect --expert-fraction 0.1",
        "robustcheck collect --expert-fraction 0.3",
    )
    entries = {
        "FetchPush-v4/ddpg": {"sha256": "n" * 64, "collect_command": new},
        "FetchPush-v4/ddpg+scaa": {"sha256": "d" * 64, "collect_command": old},  # from scratch
        "FetchPush-v4/ddpg+sareg": {"parent": {"sha256": "o" * 64}, "collect_command": new},
        "FetchPush-v4/ddpg+auto": {"parent": {"sha256": "n" * 64}, "collect_command": new},
        "FetchPush-v4/gofar+scaa": {"collect_command": old},  # its plain agent is not here
    }
    stale = stale_defended(entries)
    assert sorted(stale) == ["FetchPush-v4/ddpg+sareg", "FetchPush-v4/ddpg+scaa"]
    assert stale["FetchPush-v4/ddpg+sareg"].startswith("hardened from an earlier FetchPush-v4/ddpg")
    scans = {n: doc(20, Uniform=19, SCR_PGD=10) for n in entries}
    rows = defended_table(scans, {}, stale)
    assert [r.split(" | ")[0] for r in rows if r.startswith("| FetchPush")] == [
        "| FetchPush-v4/ddpg+auto"
    ]
    assert rows[-1].startswith("Not shown")
    assert "FetchPush-v4/ddpg+scaa: trained on other data" in rows[-1]
    assert "FetchPush-v4/gofar+scaa: its plain agent FetchPush-v4/gofar is not in" in rows[-1]


def test_a_fix_that_could_not_run_is_a_cell_not_a_crash(tmp_path):
    """A ``cannot fix`` outcome has no checks; a plain return near 0 has no relative
    change. Both still give a readable cell."""
    from robustcheck.results_fix import cell

    assert cell({"status": "cannot fix", "before": [], "after": [], "error": "no data"}) == (
        "cannot fix: no data"
    )
    real = reach_ddpg_sareg_outcome()
    real["before"][0]["mean"] = 0.2
    assert cell(real).endswith("clean 0.20 → 29.70 (plain ≈ 0)")
    assert "from scratch" not in cell(real)
    assert cell({**real, "stage": "from scratch"}).startswith("not fixed from scratch: 9.45 → ")


def test_seed_fixes_named_for_a_recipe_count_the_zoo_agent_as_seed_0(tmp_path):
    """make_multiseed_fix.sh names the seeds of a zoo agent trained on another recipe
    ``<agent><recipe>-seed<k>``; their row still takes the zoo agent's fix as seed 0, when
    the zoo agent was trained on that recipe (its collect command says so)."""
    import json

    from robustcheck.results_fix import defence_seeds_table

    real = reach_ddpg_sareg_outcome()
    for name in ("ddpg", "ddpg-e0.3-n0.2-r0.3-seed1"):
        fix = {**json.loads(json.dumps(real)), "agent": f"FetchPush-v4/{name}"}
        (tmp_path / f"fix18-FetchPush-v4-{name}-sareg.json").write_text(json.dumps(fix))
    collect = ("robustcheck collect --env FetchPush-v4 --episodes 40000 --expert-fraction 0.3 "
               "--expert-noise 0.2 --expert-random 0.3 --seed 0")  # fmt: skip
    for cmd, n in ((collect, 2), (collect.replace("0.3 --seed", "0.1 --seed"), 1)):
        manifest = {"FetchPush-v4/ddpg": {"env_id": "FetchPush-v4", "collect_command": cmd}}
        rows = defence_seeds_table(tmp_path, manifest=manifest)
        (row,) = [r for r in rows if r.startswith("| FetchPush")]
        assert row.startswith(f"| FetchPush-v4/ddpg-e0.3-n0.2-r0.3 ({n}) | not run | 0/{n} fixed")


def test_a_recorded_collect_command_is_read_as_argparse_read_it():
    """``command_recipe`` reads the flags argparse accepted, abbreviations included; and
    it may: no other ``collect`` flag is a prefix of a recipe flag, so a unique prefix of
    one recipe flag cannot have meant anything else."""
    import argparse

    from robustcheck.cli import collect as cli_collect
    from robustcheck.data.collect import _RECIPE_FLAGS, command_recipe

    parser = cli_collect.add_parser(argparse.ArgumentParser().add_subparsers())
    flags = {o for a in parser._actions for o in a.option_strings if o.startswith("--")}
    assert set(_RECIPE_FLAGS) <= flags
    for other in flags - set(_RECIPE_FLAGS):
        assert not [f for f in _RECIPE_FLAGS if f.startswith(other)], other
    words = ["--env", "FetchPush-v4", "--epi", "400", "--expert-f=0.30", "--expert-r", "0.3",
             "--se", "3", "--out", "/tmp/x"]  # fmt: skip
    args = parser.parse_args(words)  # argparse accepts these abbreviations
    got = command_recipe("robustcheck collect " + " ".join(words))
    assert got == {"env_id": "FetchPush-v4", "episodes": "400", "expert_fraction": "0.3",
                   "expert_random": "0.3", "seed": "3"}  # fmt: skip
    assert (args.episodes, args.expert_fraction, args.expert_random, args.seed) == (
        400,
        0.3,
        0.3,
        3,
    )
    # an ambiguous prefix argparse refuses is not guessed at
    assert command_recipe("robustcheck collect --expert 0.3") == {}
    # a default written out is the same recipe (reproduce writes --expert-fraction 0, the
    # zoo's command leaves it out): its seeds group with the zoo agent's
    from robustcheck.results import _data_key

    base = "robustcheck collect --env FetchReach-v4 --episodes 2000 --seed 0 --out .data/a"
    assert _data_key({"collect_command": base}) == _data_key(
        {"collect_command": base.replace("--seed 0 --out .data/a", "--expert-fraction 0 --out b")}
    )
    assert _data_key({"collect_command": base}) != _data_key(
        {"collect_command": base + " --expert-fraction 0.1"}
    )


def test_a_cached_scan_of_another_protocol_is_measured_again():
    """The page's header says seeds × episodes, ε and PGD's schedule: a cached scan of the
    same checkpoint under other settings (fewer seeds, another ε, a changed attack
    default) is not reused; scans cached before settings were recorded are."""
    from robustcheck.attacks import parse
    from robustcheck.results import EPISODES, SEEDS, as_measured_now, attack_settings

    spec = "scr-pgd(eps=0.1, target=state, neg=s-g)"
    cell = {"attack": spec, "returns": [[1.0] * EPISODES] * len(SEEDS)}
    doc = {"clean": {**cell, "attack": "none"}, "columns": {"SCR-PGD s-g": cell}}
    assert as_measured_now(doc)  # (no settings recorded: an older scan)
    assert as_measured_now({**doc, "attack_settings": [attack_settings(parse(spec))]})
    changed = {**attack_settings(parse(spec)), "steps": 20}
    assert not as_measured_now({**doc, "attack_settings": [changed]})
    fewer = {**cell, "returns": cell["returns"][:3]}
    assert not as_measured_now({**doc, "clean": fewer})
    other_eps = {**cell, "attack": spec.replace("0.1", "0.2")}
    assert not as_measured_now({**doc, "columns": {"SCR-PGD s-g": other_eps}})
