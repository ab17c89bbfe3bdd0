"""Fixtures: one live server for the session, and a stage with 000's model and the
MPC and FF+MPC+I controllers stored on it."""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import pytest

import piezolab
from server import REPO, Server

EXAMPLES = REPO / "examples"
#: 000's 1 Hz test sine in sensor volts, at 5 Hz to be short: 2.5 (1 - cos 2πft).
SINE = "sine:amp_um=2.5,offset_um=2.5,freq_hz=5,phase_rad=-1.5707963267948966"
_names = itertools.count(1)


def example(name: str) -> dict:
    """An example document of examples/."""
    return json.loads((EXAMPLES / f"{name}.json").read_text())


@pytest.fixture(scope="session")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    s = Server(tmp_path_factory.mktemp("piezolab-data"))
    yield s
    assert s.stop() == 0, s.log.read_text()


@pytest.fixture(scope="session")
def lab(server: Server) -> piezolab.Client:
    return piezolab.Client(server.url)


@dataclass
class Bench:
    """A stage of its own with 000's stage model and two controllers stored."""

    stage: piezolab.Stage
    model: piezolab.Model
    mpc: piezolab.Config
    ff_mpc_i: piezolab.Config


def new_bench(lab: piezolab.Client) -> Bench:
    """A fresh stage (so that no test waits for another's run) with its documents."""
    n = next(_names)
    stage = lab.stages.create(f"test stage {n}", "simulated 000 stage")
    model = lab.models.create(f"000 stage {n}", EXAMPLES / "ming2018-stage.json", stage.id)
    mpc = lab.configs.create(f"MPC {n}", EXAMPLES / "mpc.json")
    ff = lab.configs.create(f"FF+MPC+I {n}", EXAMPLES / "ff-mpc-i.json")
    return Bench(stage, model, mpc, ff)


@pytest.fixture
def bench(lab: piezolab.Client) -> Bench:
    return new_bench(lab)


@pytest.fixture(scope="session")
def repo() -> Path:
    return REPO
