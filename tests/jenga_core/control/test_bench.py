from __future__ import annotations

from jenga_core.bench.control import bench_control
from tests.jenga_core.control.test_toys import ToyInference, ToyModel


def test_the_control_bench_counts_its_decisions() -> None:
    model = ToyModel()
    result = bench_control(model, ToyInference(model), pushes=2, steps=3)
    assert result.decisions == 6
    assert result.model == "ToyModel" and result.inference == "ToyInference"
    assert 1.0 <= result.concepts_rolled_out <= 4.0
    assert result.inference_ms > 0 and result.mpc_ms > 0
    assert result.decisions_per_second == result.decisions / result.seconds
