"""Shared fixtures: the repository, the built `kincal` binary and the demo's data."""
import os
import pathlib
import subprocess

import pytest

import kincal

REPO = pathlib.Path(__file__).resolve().parents[3]


@pytest.fixture(scope="session")
def kincal_bin():
    """The CLI built by `cargo build --release` (or $KINCAL_BIN); a missing binary fails."""
    path = pathlib.Path(os.environ.get("KINCAL_BIN", REPO / "target" / "release" / "kincal"))
    assert path.is_file(), f"{path}: build it with `cargo build --release -p kincal-cli`"
    return path


@pytest.fixture(scope="session")
def demo_dir(kincal_bin, tmp_path_factory):
    """`kincal demo --quick`'s output folder (data_460mm.csv, ...)."""
    out = tmp_path_factory.mktemp("demo") / "run"
    subprocess.run([kincal_bin, "demo", "--quick", "--out", out], check=True, capture_output=True)
    return out


@pytest.fixture(scope="session")
def puma():
    return kincal.Model.builtin("puma560")


@pytest.fixture(scope="session")
def paper():
    return kincal.Fixture.builtin("paper")


@pytest.fixture(scope="session")
def sim(puma, paper):
    """1500 ball-bar readings of a perturbed PUMA at random configurations, seed 7."""
    return kincal.simulate(puma, paper, random=1500, seed=7)
