"""Readings from numpy arrays: units, layouts, bad shapes and values; forward kinematics."""
import numpy as np
import pytest

import kincal


def arrays(readings):
    return dict(joints=readings.joints, lengths_mm=readings.lengths_mm,
                chuck=readings.chuck, sphere=readings.sphere, bar=readings.bar)


def test_arrays_give_the_simulated_readings_back(sim, puma, paper):
    a = arrays(sim.readings)
    again = kincal.Readings.from_arrays(puma, a.pop("joints"), pose_id=sim.readings.pose_id, **a)
    assert again.to_csv(puma, paper) == sim.readings.to_csv(puma, paper)


def test_radians_and_degrees_give_the_same_calibration(sim, puma, paper):
    a = arrays(sim.readings)
    deg = a.pop("joints")
    in_deg = kincal.Readings.from_arrays(puma, deg, **a)
    in_rad = kincal.Readings.from_arrays(puma, np.radians(deg), units="rad", **a)
    assert np.allclose(in_rad.joints, deg, rtol=1e-14, atol=1e-12)
    r_deg = kincal.calibrate(puma, paper, in_deg)
    r_rad = kincal.calibrate(puma, paper, in_rad)
    assert r_deg.held_fixed == r_rad.held_fixed
    v_deg, v_rad = r_deg.parameters.values, r_rad.parameters.values
    assert np.all(np.abs(v_deg - v_rad) <= 1e-9 * np.maximum(np.abs(v_deg), 1.0))
    # Radians given as degrees are caught by nothing but the fit: it is far worse.
    assert np.abs(np.radians(deg)).max() < 2 * np.pi


def test_layout_and_dtype_do_not_matter(sim, puma, paper):
    a = arrays(sim.readings)
    joints = a.pop("joints")
    c_order = kincal.Readings.from_arrays(puma, joints, **a)
    fortran = kincal.Readings.from_arrays(puma, np.asfortranarray(joints), **a)
    strided = kincal.Readings.from_arrays(puma, np.repeat(joints, 2, axis=1)[:, ::2], **a)
    as_list = kincal.Readings.from_arrays(puma, joints.tolist(), **{**a, "chuck": a["chuck"].tolist()})
    ref = c_order.to_csv(puma, paper)
    for other in (fortran, strided, as_list):
        assert other.to_csv(puma, paper) == ref


@pytest.mark.parametrize(
    "joints, message",
    [
        (np.zeros((4, 5)), r"joints: expected shape \(n, 6\).*got \(4, 5\)"),
        (np.zeros(6), r"joints: expected shape \(n, 6\).*got \(6,\)"),
        (np.zeros((2, 3, 6)), r"got \(2, 3, 6\)"),
        ("abc", r"joints: not an array of numbers"),
    ],
)
def test_bad_joint_shapes_raise(puma, joints, message):
    with pytest.raises(kincal.KincalError, match=message):
        kincal.Readings.from_arrays(puma, joints, lengths_mm=np.ones(4), chuck=1, sphere=1)


def test_nan_and_inf_raise_naming_the_cell(puma):
    q = np.zeros((4, 6))
    q[2, 3] = np.nan
    with pytest.raises(kincal.KincalError, match=r"joints\[2, 3\] = NaN: every value must be a finite"):
        kincal.Readings.from_arrays(puma, q, lengths_mm=np.ones(4), chuck=1, sphere=1)
    lengths = np.array([460.0, np.inf, 460.0, 460.0])
    with pytest.raises(ValueError, match=r"lengths_mm\[1\] = inf"):
        kincal.Readings.from_arrays(puma, np.zeros((4, 6)), lengths_mm=lengths, chuck=1, sphere=1)
    with pytest.raises(kincal.KincalError, match=r"positions_mm: expected shape \(n, 3\)"):
        kincal.Readings.from_arrays(puma, np.zeros((4, 6)), positions_mm=np.zeros((4, 2)))
    with pytest.raises(kincal.KincalError, match=r"lengths_mm: 3 rows for 4 rows of joints"):
        kincal.Readings.from_arrays(puma, np.zeros((4, 6)), lengths_mm=np.ones(3), chuck=1, sphere=1)
    with pytest.raises(kincal.KincalError, match=r"chuck\[0\] = 0: chuck ids are numbered from 1"):
        kincal.Readings.from_arrays(puma, np.zeros((4, 6)), lengths_mm=np.ones(4), chuck=0, sphere=1)
    with pytest.raises(kincal.KincalError, match=r"needs chuck ids"):
        kincal.Readings.from_arrays(puma, np.zeros((4, 6)), lengths_mm=np.ones(4), sphere=1)
    with pytest.raises(kincal.KincalError, match=r'units = "grad"'):
        kincal.Readings.from_arrays(puma, np.zeros((4, 6)), lengths_mm=np.ones(4), chuck=1, sphere=1,
                                    units="grad")


def test_an_id_the_fixture_lacks_is_the_library_error(puma, paper):
    r = kincal.Readings.from_arrays(puma, np.zeros((4, 6)), lengths_mm=np.full(4, 460.0), chuck=7, sphere=1)
    with pytest.raises(kincal.KincalError, match=r"reading 1: chuck 7 does not exist"):
        kincal.calibrate(puma, paper, r)


def test_bad_csv_names_file_line_and_column(puma, paper, sim, tmp_path):
    lines = sim.readings.to_csv(puma, paper).splitlines()
    header = lines[0].split(",")
    row = lines[2].split(",")
    row[header.index("length_mm")] = "abc"
    lines[2] = ",".join(row)
    path = tmp_path / "bad.csv"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(kincal.FileFormatError) as e:
        kincal.Readings.from_csv(path, puma, paper)
    assert e.value.path == str(path) and e.value.line == 3 and e.value.field == "length_mm"
    assert f"{path}:3: column length_mm:" in str(e.value)


def rot(axis, deg):
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    r = np.eye(4)
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    return r


def reference_fk(model, q):
    """T = L1 J1 ... Ln Jn L(n+1), written here from the README's conventions, not kincal's code."""
    p = model.parameters
    t = np.eye(4)
    for k in range(1, model.n_joints + 2):
        x, y, z, a, b, g = (p[f"L{k}.{w}"] for w in ("x", "y", "z", "alpha", "beta", "gamma"))
        link = np.eye(4)
        link[:3, 3] = x, y, z
        t = t @ link @ rot("z", a) @ rot("y", b) @ rot("x", g)
        if k <= model.n_joints:
            t = t @ rot("z", p[f"J{k}.offset"] + p[f"J{k}.scale"] * q[k - 1])
    return t


def test_forward_kinematics_matches_an_independent_reference(sim):
    model = sim.truth  # every parameter perturbed
    rng = np.random.default_rng(11)
    q = rng.uniform(-150, 150, size=(50, 6))
    got = model.forward_kinematics(q)
    assert got.shape == (50, 4, 4)
    want = np.stack([reference_fk(model, row) for row in q])
    assert np.allclose(got, want, rtol=0, atol=1e-9)
    assert np.allclose(model.forward_kinematics(np.radians(q), units="rad"), got, rtol=0, atol=1e-9)
    assert np.array_equal(model.forward_kinematics(q[3]), got[3])


def test_positions_recover_the_truth(sim, puma, paper):
    """Noise-free tracker positions of the true robot: calibration reproduces them to 1e-6 mm."""
    truth = sim.truth
    rng = np.random.default_rng(5)
    q = rng.uniform(-90, 90, size=(300, 6))
    sphere = np.append(paper.spheres_mm[1], 1.0)
    positions = (truth.forward_kinematics(q) @ sphere)[:, :3]
    readings = kincal.Readings.from_arrays(puma, q, positions_mm=positions, sphere=2)
    report = kincal.calibrate(puma, paper, readings)
    q_new = rng.uniform(-90, 90, size=(100, 6))
    want = (truth.forward_kinematics(q_new) @ sphere)[:, :3]
    got = (report.calibrated_model().forward_kinematics(q_new) @ sphere)[:, :3]
    assert np.abs(got - want).max() < 1e-6
    assert report.residuals[0]["rms"] < 1e-6
