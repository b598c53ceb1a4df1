"""Models and fixtures: built-in, TOML and URDF, round trips."""
import numpy as np
import pytest

import kincal
from conftest import REPO

UR5 = REPO / "crates" / "kincal" / "tests" / "data" / "urdf" / "ur5_robot.urdf"


def test_urdf_round_trip(tmp_path):
    ur5 = kincal.Model.from_urdf(UR5, base_link="base_link", tip_link="ee_link")
    assert ur5.n_joints == 6 and ur5.joint_kinds == ["revolute"] * 6
    text = ur5.to_urdf()
    assert '<link name="ee_link"' in text and '<link name="base_link"' in text
    path = tmp_path / "ur5_again.urdf"
    path.write_text(text)
    again = kincal.Model.from_urdf(path, base_link="base_link", tip_link="ee_link")
    assert again.parameters.names == ur5.parameters.names
    assert np.allclose(again.parameters.values, ur5.parameters.values, rtol=0, atol=1e-9)
    q = np.random.default_rng(1).uniform(-180, 180, size=(100, 6))
    assert np.allclose(again.forward_kinematics(q), ur5.forward_kinematics(q), rtol=0, atol=1e-9)
    # The UR5's end link is 0.0823 m beyond wrist 3 along its y axis: 82.3 mm.
    home = ur5.forward_kinematics(np.zeros(6))
    assert home[3, 3] == 1.0 and np.linalg.norm(home[:3, 3]) > 500.0


def test_urdf_errors_name_the_file(tmp_path):
    with pytest.raises(kincal.KincalError, match="ur5_robot.urdf.*gripper"):
        kincal.Model.from_urdf(UR5, tip_link="gripper")


def test_toml_round_trips_are_exact(sim, paper, tmp_path):
    model = sim.truth
    path = tmp_path / "truth.toml"
    path.write_text(model.to_toml())
    again = kincal.Model.from_toml(path)
    assert np.array_equal(again.parameters.values, model.parameters.values)
    fx = kincal.Fixture.from_toml_string(paper.to_toml())
    assert np.array_equal(fx.chucks_mm, paper.chucks_mm)
    assert fx.bars == paper.bars and fx.sigmas == paper.sigmas


def test_parameters_table(puma):
    p = puma.parameters
    assert len(p) == 54 and p.names[:3] == ["L1.x", "L1.y", "L1.z"]
    assert p.units[:6] == ["mm"] * 3 + ["deg"] * 3
    assert p["J6.scale"] == 1.0 and p.to_dict()["J6.scale"]["unit"] == "-"
    with pytest.raises(KeyError):
        p["L9.q"]
    moved = puma.with_values(p.values + 0.5)
    assert np.array_equal(moved.parameters.values, p.values + 0.5)


def test_bad_toml_names_line_and_field(tmp_path):
    text = kincal.Model.builtin("puma560").to_toml().replace("x_mm = ", "x_mm = \"oops\" #", 1)
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(kincal.FileFormatError) as e:
        kincal.Model.from_toml(path)
    assert e.value.path == str(path) and e.value.line is not None and e.value.field == "x_mm"


def test_unknown_builtins():
    with pytest.raises(kincal.KincalError, match="not a built-in model"):
        kincal.Model.builtin("r2d2")
    with pytest.raises(kincal.KincalError, match="not a built-in fixture"):
        kincal.Fixture.builtin("lab")
