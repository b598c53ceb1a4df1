"""plan, simulate, identifiability and validate give what the CLI gives for the same input."""
import json
import subprocess

import numpy as np
import pytest

import kincal


def run(kincal_bin, *args):
    return subprocess.run([kincal_bin, *map(str, args)], check=True, capture_output=True, text=True)


@pytest.fixture(scope="module")
def small_plan(puma, paper):
    return kincal.plan(puma, paper, bar="bar460", latitudes_deg=[20, 40, 60],
                       longitudes_deg=[150, 180, 210], pairings=[(1, 1), (2, 3)])


def test_plan_and_simulate_match_the_cli(kincal_bin, puma, paper, small_plan, tmp_path):
    run(kincal_bin, "plan", "--out", tmp_path / "plan.csv", "--latitudes", "20,60,3",
        "--longitudes", "150,210,3", "--pairings", "1-1,2-3")
    assert small_plan.to_csv() == (tmp_path / "plan.csv").read_text()
    assert small_plan.n_data > 0 and small_plan.joints.shape[1] == 6
    assert small_plan.report()["planned"] == small_plan.n_data

    # The unidirectional approach, as the CLI plans it.
    run(kincal_bin, "plan", "--out", tmp_path / "approach.csv", "--latitudes", "20,60,3",
        "--longitudes", "150,210,3", "--pairings", "1-1,2-3", "--approach-deg", 1)
    approached = kincal.plan(puma, paper, latitudes_deg=[20, 40, 60],
                             longitudes_deg=[150, 180, 210], pairings=[(1, 1), (2, 3)],
                             approach_deg=1.0)
    assert approached.to_csv() == (tmp_path / "approach.csv").read_text()
    assert approached.n_via > small_plan.n_via
    with pytest.raises(kincal.KincalError, match="approach_deg"):
        kincal.plan(puma, paper, approach_deg=-1.0)

    run(kincal_bin, "simulate", "--plan", tmp_path / "plan.csv", "--seed", 4,
        "--out", tmp_path / "data.csv", "--truth-out", tmp_path / "truth.toml")
    sim = kincal.simulate(puma, paper, small_plan, seed=4)
    assert sim.readings.to_csv(puma, paper) == (tmp_path / "data.csv").read_text()
    assert sim.truth.to_toml() == (tmp_path / "truth.toml").read_text()


def test_identifiability_and_validate_match_the_cli(kincal_bin, demo_dir, puma, paper):
    data = demo_dir / "data_460mm.csv"
    readings = kincal.Readings.from_csv(data, puma, paper)
    cli = json.loads(run(kincal_bin, "identifiability", "--data", data, "--json").stdout)
    mine = kincal.identifiability(puma, paper, readings)
    assert mine.rank == cli["analysis"]["rank"] == 36
    assert mine.to_dict() == cli["analysis"]
    assert mine.fixed == [p["name"] for p in cli["analysis"]["fixed"]]
    assert np.array_equal(mine.singular_values, cli["analysis"]["singular_values"])

    calibrated = demo_dir / "calibrated.toml"
    cli = json.loads(run(kincal_bin, "validate", "--model", calibrated, "--data", data,
                         "--reference", "puma560", "--json").stdout)
    mine = kincal.validate(kincal.Model.from_toml(calibrated), paper, readings, reference=puma)
    assert mine["model"] == cli["after"] and mine["reference"] == cli["before"]
    assert mine["model"][0]["rms"] < 0.2 < mine["reference"][0]["rms"]


def test_options_reach_the_library(sim, puma, paper):
    r = sim.readings
    with pytest.raises(kincal.KincalError, match=r'fix: unknown parameter "L9.x"'):
        kincal.calibrate(puma, paper, r, fix=["L9.x"])
    with pytest.raises(kincal.KincalError, match="needs loss_scale"):
        kincal.calibrate(puma, paper, r, loss="huber")
    held = kincal.calibrate(puma, paper, r, fix=["L3.x"])
    assert "L3.x" in held.held_fixed
    one = kincal.calibrate(puma, paper, r, max_iterations=1)
    assert one.termination == "MaxIterations" and not one.usable
    robust = kincal.calibrate(puma, paper, r, loss="huber", loss_scale=2.0)
    assert robust.to_dict()["summary"]["loss"] == {"kind": "huber", "scale": 2.0}
    with pytest.raises(kincal.KincalError, match="sigmas: unknown key"):
        kincal.calibrate(puma, paper, r, sigmas={"ballbar": 0.1})
