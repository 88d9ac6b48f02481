"""The spring-mass-damper reproduction (PAPER.md 5.1): model facts, the quick run's claims and JSON contract."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from pikempc.models import spring_mass_damper as smd

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "spring_mass_damper.py"


def load_example():
    spec = importlib.util.spec_from_file_location("spring_mass_damper_example", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up here
    spec.loader.exec_module(module)
    return module


def test_true_step_is_the_exact_damped_flow():
    x = np.array([[0.1, -0.05], [0.0, 0.1]])
    a = np.array([[0.0, 1.0], [-1.0, -0.5]])
    expected = x @ scipy.linalg.expm(0.1 * a).T
    np.testing.assert_allclose(smd.true_model()(x), expected, rtol=1e-13, atol=1e-15)


def test_prior_conserves_the_undamped_energy():
    traj = smd.prior_model().rollout([0.1, 0.1], 200)[0]
    energy = 0.5 * (traj[:, 0] ** 2 + traj[:, 1] ** 2)
    np.testing.assert_allclose(energy, energy[0], rtol=1e-12)


def test_true_model_agrees_with_the_continuous_model_under_rk4():
    import pikempc as pk

    rk4 = pk.discretize(smd.continuous_model(), smd.DT, method="rk4", substeps=20)
    x = pk.uniform_box(*smd.FULL_REGION, 10, rng=0)
    np.testing.assert_allclose(rk4(x), smd.true_model()(x), atol=1e-12)


def test_sampled_data_lie_in_the_region_with_small_noise():
    data = smd.sample_data(smd.PARTIAL_REGION, 200, rng=3)
    assert np.all(data.X >= 0) and np.all(data.X <= 0.15)
    residual = data.Y - smd.true_model()(data.X)
    assert 5e-6 < residual.std() < 2e-5


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("smd")
    result = load_example().main(["--quick", "--out", str(out), "--seed", "0"])
    return out, result


def test_quick_run_writes_the_json_contract_and_figures(quick_run):
    out, result = quick_run
    on_disk = json.loads((out / "spring_mass_damper.json").read_text())
    assert on_disk["error_study"] == json.loads(json.dumps(result["error_study"]))
    for key in ("error_study", "error_study_tuned"):
        assert [row["M"] for row in on_disk[key]] == load_example().QUICK_M
        for row in on_disk[key]:
            for method in ("pike", "data_driven", "prior"):
                stats = row[method]
                assert stats["q1"] <= stats["median"] <= stats["q3"]
    assert (out / "spring_mass_damper_phase.png").stat().st_size > 10_000
    assert (out / "spring_mass_damper_error.png").stat().st_size > 10_000


def test_paper_claim_pike_an_order_of_magnitude_better_for_small_m(quick_run):
    _, result = quick_run
    for row in result["error_study"]:
        if row["M"] <= 200:
            assert row["pike"]["median"] * 10 <= row["data_driven"]["median"], row
            assert row["pike"]["median"] < row["prior"]["median"], row


def test_paper_claim_pike_generalises_from_the_partial_region(quick_run):
    _, result = quick_run
    check = result["generalisation_partial_to_full"]
    assert check["pike"]["median"] * 10 <= check["data_driven"]["median"]
    assert check["pike"]["median"] * 10 <= check["prior"]["median"]


def load_study_helpers():
    spec = importlib.util.spec_from_file_location("_study_helpers", EXAMPLE.parent / "_study.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_serial_and_process_executors_write_the_same_json(tmp_path):
    example, helpers = load_example(), load_study_helpers()
    runs = {e: example.main(["--quick", "--seeds", "1", "--out", str(tmp_path / e), "--executor", e, "--workers", "2"]) for e in ("serial", "processes")}
    assert runs["serial"]["execution"]["executor"] == "serial" and runs["processes"]["execution"]["executor"] == "processes"
    assert runs["serial"]["settings"]["data_seeds"] == [0]
    on_disk = {e: json.loads((tmp_path / e / "spring_mass_damper.json").read_text()) for e in runs}
    assert helpers.without_timings(on_disk["serial"]) == helpers.without_timings(on_disk["processes"])
