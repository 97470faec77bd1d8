"""Shared fixtures: the repository's own configuration files and models built from them."""

from __future__ import annotations

from pathlib import Path

import pytest

from dualarm_sim.model import build_model, load_description

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "config"


@pytest.fixture(scope="session")
def description():
    return load_description(CONFIG / "dualarm.yaml")


@pytest.fixture()
def nominal_arms(description):
    return build_model(description)


@pytest.fixture()
def plant_arms(description):
    return build_model(description, plant=True)
