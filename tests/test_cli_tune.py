"""``flexobs tune`` and ``flexobs experiment multisine`` (flexobs.cli.tune, cli.identify): the
log the generator writes is the log tune reads, and the G file it writes is what
``flexobs design --kalman-g`` and the .ssv generator take."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flexobs.cli import main
from flexobs.design import design_observer
from flexobs.model.params import NOMINAL
from flexobs.ssp.ssv import read_ssv

NOISE = ["--encoder-bits", "16", "--noise-std", "2e-05"]


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    path = tmp_path_factory.mktemp("tune") / "log.csv"
    argv = ["experiment", "multisine", "--stop-time", "1.2", "--torque-noise-std", "0.05"]
    assert main([*argv, *NOISE, "--seed", "1", "--out", str(path), "--json"]) == 0
    return path


def test_experiment_writes_the_log_with_a_gyro(log, capsys):
    header = log.read_text().splitlines()[0]
    assert header == "time,Iref2,q2m,dq2,dq2m"
    assert len(log.read_text().splitlines()) == 1 + 3000


def test_tune_innovations_writes_a_g_that_design_accepts(log, tmp_path, capsys):
    capsys.readouterr()
    g = tmp_path / "G.json"
    argv = ["tune", str(log), "--model", "6", "--observer", "kalman", "--coulomb", *NOISE]
    assert main([*argv, "--out", str(g), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["method"] == "innovations" and out["variant"] == "6K+coulomb"
    # the compensation's error counts as torque noise (tests/test_tuning.py)
    assert 0.9 <= out["estimate"]["torque_noise_std"] / 0.05 <= 1.6
    assert out["after"]["ljung_box"] < out["before"]["ljung_box"]
    G = np.array(json.loads(g.read_text()))
    assert G.shape == (6, 1)
    # design --kalman-g with the same R options: the tuned gain; --ssv writes it
    ssv = tmp_path / "ssv"
    design = ["design", "--model", "6", "--observer", "kalman", "--coulomb", "--kalman-g", str(g)]
    assert main([*design, *NOISE, "--ssv", str(ssv)]) == 0
    d = design_observer("6K+coulomb", NOMINAL, kalman_G=G, encoder_bits=16, noise_std=2e-5)
    assert np.allclose(d.L, out["L"], rtol=1e-9, atol=0)
    stored = read_ssv(ssv / "6K+coulomb.Observer.ssv")
    L = np.array([stored[f"L[{i + 1}]"] for i in range(6)])
    assert np.allclose(L, d.L, rtol=1e-9, atol=0)


def test_tune_gyro_prints_the_fits(log, tmp_path, capsys):
    capsys.readouterr()
    g = tmp_path / "G.json"
    argv = ["tune", str(log), "--model", "6", "--observer", "kalman", "--gyro", "dq2"]
    assert main([*argv, *NOISE, "--max-evaluations", "20", "--out", str(g)]) == 0
    text = capsys.readouterr().out
    assert "fit of dq2 %, held out" in text and f"wrote {g}" in text
    assert "--kalman-g" in text
    assert np.array(json.loads(g.read_text())).shape == (6, 6)
