"""The Python calibration is the CLI's: same data, same workflow, same numbers."""
import json
import subprocess

import numpy as np

import kincal


def rel_close(a, b, rel):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return np.all(np.abs(a - b) <= rel * np.maximum(np.abs(b), 1.0))


def test_demo_calibration_matches_cli_json(kincal_bin, demo_dir, puma, paper, tmp_path):
    data = demo_dir / "data_460mm.csv"
    # The demo weighs its ball-bar readings by the paper's 0.084 mm.
    out = subprocess.run(
        [kincal_bin, "calibrate", "--data", data, "--out", tmp_path / "cal.toml", "--json",
         "--sigma", "ballbar_mm=0.084"],
        check=True, capture_output=True, text=True,
    )
    cli = json.loads(out.stdout)

    readings = kincal.Readings.from_csv(data, puma, paper)
    report = kincal.calibrate(puma, paper, readings, sigmas={"ballbar_mm": 0.084})
    assert report.usable, report.verdict

    cli_after = [row["after"] for row in cli["parameters"]]
    assert [row["name"] for row in cli["parameters"]] == report.parameters.names
    assert rel_close(report.parameters.values, cli_after, 1e-12)
    assert report.held_fixed == cli["held_fixed"]
    assert report.iterations == cli["summary"]["iterations"]
    cli_std = [np.nan if row["std_dev"] is None else row["std_dev"] for row in cli["parameters"]]
    assert np.array_equal(np.isnan(report.sigmas), np.isnan(cli_std))
    assert rel_close(np.nan_to_num(report.sigmas), np.nan_to_num(cli_std), 1e-12)
    # The dict is the CLI's JSON but for the field the CLI adds.
    mine = report.to_dict()
    assert set(cli) - set(mine) <= {"model_written", "validation"}
    assert mine["summary"]["params"] == cli["summary"]["params"]

    # The calibrated model the CLI wrote has the same values.
    written = kincal.Model.from_toml(tmp_path / "cal.toml")
    assert rel_close(written.parameters.values, report.calibrated_model().parameters.values, 1e-12)


def test_json_and_dict_agree(sim, puma, paper):
    report = kincal.calibrate(puma, paper, sim.readings)
    assert json.loads(report.to_json()) == report.to_dict()
    assert report.to_dict()["schema"] == "kincal.calibration/1"


def test_covariance_matches_sigmas(sim, puma, paper):
    report = kincal.calibrate(puma, paper, sim.readings)
    cov, names = report.covariance, report.covariance_names
    assert cov.shape == (len(names), len(names))
    assert np.allclose(cov, cov.T, rtol=0, atol=1e-15 * np.abs(cov).max())
    sig = dict(zip(report.parameters.names, report.sigmas))
    for k, name in enumerate(names):
        if not np.isnan(sig[name]):
            # The covariance is in the identification chart; a link angle's sigma is converted to
            # alpha/beta/gamma, which differs from the chart axis by the link's small tilt.
            angle = name.endswith((".alpha", ".beta", ".gamma"))
            tol = 1e-2 if angle else 1e-9
            assert abs(np.sqrt(cov[k, k]) - sig[name]) <= tol * sig[name]
    # Free unknowns have a sigma, held ones none.
    fixed = report.parameters.fixed
    assert set(names) == {n for n, f in zip(report.parameters.names, fixed) if not f}
    assert np.all(np.isnan(report.sigmas[fixed]))


def test_recovers_the_truth(sim, puma, paper):
    """Held-out end-point positions of the calibrated model are near the true robot's."""
    report = kincal.calibrate(puma, paper, sim.readings)
    assert report.usable, report.verdict
    rng = np.random.default_rng(3)
    q = rng.uniform(-60, 60, size=(200, 6))
    sphere = np.append(paper.spheres_mm[0], 1.0)
    truth = sim.truth.forward_kinematics(q) @ sphere
    before = puma.forward_kinematics(q) @ sphere
    after = report.calibrated_model().forward_kinematics(q) @ sphere
    err_before = np.linalg.norm(before - truth, axis=1).max()
    err_after = np.linalg.norm(after - truth, axis=1).max()
    assert err_before > 1.0  # mm: the perturbed robot is far from design
    assert err_after < 0.1 * err_before
