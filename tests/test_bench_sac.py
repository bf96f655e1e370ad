"""bench/bench_sac.py's argument handling (the runs themselves take hours)."""

import importlib.util
from pathlib import Path

import pytest

BENCH_SAC = Path(__file__).resolve().parent.parent / "bench" / "bench_sac.py"


@pytest.fixture(scope="module")
def bench_sac():
    spec = importlib.util.spec_from_file_location("bench_sac", BENCH_SAC)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("name", ["x/../../sac/reach", "../sac", "a/b", "..", ".hidden", "a b"])
def test_variant_names_cannot_leave_the_variants_folder(bench_sac, name):
    with pytest.raises(SystemExit, match="use letters, digits"):
        bench_sac.parse_variant(name, [])


def test_variant_overrides_are_parsed_to_sac_argument_types(bench_sac):
    name, values = bench_sac.parse_variant("utd05.b-2", ["gradient_steps=2", "net_arch=128,128", "her=true"])
    assert name == "utd05.b-2" and values == {"gradient_steps": 2, "net_arch": (128, 128), "her": True}
    with pytest.raises(SystemExit, match="expected KEY=VALUE"):
        bench_sac.parse_variant("v", ["no_such_option=1"])
