"""`rabic sweep`'s grid: parsing, checks before any run (the key named, what exists listed),
the runs of a grid and their configuration hashes, overrides, the claims adapter."""

from __future__ import annotations

import types
from pathlib import Path

import pytest

from controller_service.params import RabicParams, load_shipped
from rabic_contract.errors import ParameterError
from rabic_scenarios.catalog import SCENARIOS, get_scenario
from rabic_scenarios.overrides import apply_params, apply_scene
from rabic_scenarios.runner import RunOptions, run_config_hash, scenario_params, scenario_scene
from rabic_scenarios.sweep.claims_api import BUILTIN_CLAIMS, adapt_module, evaluate_point, normalise
from rabic_scenarios.sweep.grid import load_grid, parse_pairs, parse_set, points_of
from rabic_scenarios.sweep.plan import plan_runs
from robot_emulator.scenes import WMMSceneParams


def test_parse_set_values_arrays_and_scaling() -> None:
    assert parse_set("scene.red_box_mass_kg=[5, 20]").values == (5, 20)
    assert parse_set("scene.red_box_solref=[[0.05, 1], [0.1, 1]]").values == ([0.05, 1], [0.1, 1])
    axis = parse_set("params.k1*=[0.5,2]")
    assert axis.key == "params.k1*" and axis.values == (0.5, 2)


@pytest.mark.parametrize(
    ("text", "names"),
    [
        ("scene.red_box_mass_kg", "KEY=VALUE"),
        ("scene.red_box_mass_kg=[5,", "is not JSON"),
        ("scene.red_box_mass_kg=5", "a JSON list"),
        ("scene.red_box_mass_kg=[]", "empty list"),
    ],
)
def test_parse_set_rejects(text: str, names: str) -> None:
    with pytest.raises(ParameterError, match=names.replace("[", r"\[")):
        parse_set(text)


def test_pairs() -> None:
    assert parse_pairs("A.3:B.3") == ("A.3", "B.3")
    assert parse_pairs("C:D,A.1:B.1") == ("C", "D", "A.1", "B.1")
    assert set(parse_pairs("all")) == set(SCENARIOS)
    with pytest.raises(ParameterError, match=r"scenario.*A\.9.*A\.1"):
        parse_pairs("A.9:B.3")


def test_product_order_first_axis_slowest() -> None:
    pts = points_of([parse_set("duration=[1, 2]"), parse_set("scene.box_mass_kg=[3, 4, 5]")])
    assert [tuple(p.values.values()) for p in pts] == [(1, 3), (1, 4), (1, 5), (2, 3), (2, 4), (2, 5)]
    assert [p.index for p in pts] == list(range(6))


def _plan(pairs: str, *sets: str):  # type: ignore[no-untyped-def]
    return plan_runs(parse_pairs(pairs), [parse_set(s) for s in sets], write_outputs=False)


@pytest.mark.parametrize(
    ("pairs", "sets", "names", "lists"),
    [
        ("A.3:B.3", ["scene.nope=[1]"], "scene.nope", "red_box_mass_kg"),
        ("C:D", ["scene.red_box_mass_kg=[1]"], "scene.red_box_mass_kg", "box_mass_kg"),
        ("A.3:B.3", ["params.nope=[1]"], "params.nope", "impedance.Br"),
        ("A.3:B.3", ["nope=[1]"], "nope", "scene.<field>"),
        ("A.3:B.3", ["scene.red_box_solref=[0.1]"], "scene.red_box_solref", "list of 2 numbers"),
        ("A.3:B.3", ["scene.red_box_mass_kg=[-1]"], "red_box_mass_kg", ""),
        ("A.3:B.3", ["params.k1=[[1, 2]]"], "params.k1", "9 numbers|exactly 9"),
        ("A.3:B.3", ["scene.caster_kind=[1]"], "scene.caster_kind", "a string"),
        ("A.3:B.3", ["duration=[0]"], "duration", "> 0"),
        ("A.3:B.3", ["duration=[1]", "duration=[2]"], "duration", "twice"),
    ],
)
def test_bad_axes_are_one_clear_error(pairs: str, sets: list[str], names: str, lists: str) -> None:
    with pytest.raises(ParameterError) as info:
        _plan(pairs, *sets)
    assert names in str(info.value)
    if lists:
        assert any(part in str(info.value) for part in lists.split("|")), str(info.value)


def test_plan_hashes_and_shares_runs() -> None:
    plan = _plan("A.3:B.3", "scene.red_box_mass_kg=[5, 20]", "params.k1*=[1, 2]")
    assert len(plan.points) == 4
    # params.k1 exists only on RABIC: PD runs once per mass, RABIC once per point
    assert sorted(r.scenario for r in plan.runs.values()) == ["A.3", "A.3", "B.3", "B.3", "B.3", "B.3"]
    assert plan.cells[(0, "A.3")] == plan.cells[(1, "A.3")] != plan.cells[(2, "A.3")]
    again = _plan("A.3:B.3", "scene.red_box_mass_kg=[5, 20]", "params.k1*=[1, 2]")
    assert list(again.runs) == list(plan.runs)  # the hash is a pure function of the config
    # the same configuration spelled another way is the same run: x1 is the paper's value
    paper = run_config_hash(get_scenario("B.3"), RunOptions())
    scaled = run_config_hash(get_scenario("B.3"), RunOptions(params={"k1*": 1.0}))
    assert paper == scaled
    assert run_config_hash(get_scenario("B.3"), RunOptions(duration_s=1.0)) != paper


def test_overrides_reach_scene_and_params() -> None:
    sc = get_scenario("B.3")
    opts = RunOptions(
        scene={"box_mass_kg*": 0.5, "red_box_solref": [0.05, 1]},
        params={"k1*": 2, "impedance.Br": 7, "l1": 2},
    )
    scene = scenario_scene(sc, opts)
    assert isinstance(scene, WMMSceneParams)
    assert scene.red_box_mass_kg == 10.0 and scene.red_box_solref == (0.05, 1.0)
    params = scenario_params(sc, opts)
    paper = load_shipped(sc.params)
    assert isinstance(params, RabicParams) and isinstance(paper, RabicParams)
    assert params.k1 == tuple(2 * k for k in paper.k1)
    assert params.impedance.Br == (7.0,) * paper.dof and params.impedance.Mr == paper.impedance.Mr
    assert params.l1 == 2 and params.n_terms == paper.n_terms + 1
    with pytest.raises(ParameterError, match="l1"):
        apply_params(paper, {"l1": 1.5})
    with pytest.raises(ParameterError, match="no_obstacle"):  # not a sweepable field
        apply_scene("wmm", WMMSceneParams(), {"no_obstacle": True})


def test_grid_file(tmp_path: Path) -> None:
    path = tmp_path / "grid.toml"
    path.write_text('pairs = "A.3:B.3"\n[set]\n"scene.box_mass_kg*" = [0.5, 1, 2]\nduration = [1.0]\n')
    pairs, axes = load_grid(path)
    assert pairs == "A.3:B.3" and [a.key for a in axes] == ["scene.box_mass_kg*", "duration"]
    path.write_text("[sets]\n")
    with pytest.raises(ParameterError, match="sets"):
        load_grid(path)


def test_builtin_claims_and_adapter() -> None:
    a3 = {"final_contact_force_N": 200.0, "peak_contact_force_N": 250.0, "post_impact_mean_force_N": 240.0}
    b3 = {"post_impact_mean_force_N": 40.0}
    ev = evaluate_point(BUILTIN_CLAIMS, {"A.3": a3, "B.3": b3})
    assert ev["pd_keeps_pressing_heavy_box"] == (True, {"A.3 final F [N]": 200.0, "A.3 peak F [N]": 250.0})
    assert ev["rabic_presses_less_than_pd"] is not None and ev["rabic_presses_less_than_pd"][0] is True
    assert ev["fr3_rabic_torque_relaxes"] is None  # C and D did not run
    assert normalise(types.SimpleNamespace(holds=False, figures={"x": 1})) == (False, {"x": 1.0})
    assert normalise(True) == (True, {})


def test_adapter_of_the_claims_module() -> None:
    """The shape of :mod:`rabic_scenarios.claims`: specs with a predicate and its roles, the
    predicate taking the runs' metrics positionally and returning a result with figures."""
    fig = types.SimpleNamespace

    def toppled(a: dict[str, object]) -> object:
        """The light box falls.

        More text."""
        return fig(
            holds=a["box_toppled"] is True,
            figures=(fig(name="box_toppled", value=a["box_toppled"], op="==", bound=True),),
        )

    def less(a: dict[str, float], b: dict[str, float]) -> object:
        return fig(
            holds=b["f"] < a["f"], figures=(fig(name="ratio", value=b["f"] / a["f"], op="<=", bound=0.25),)
        )

    module = types.SimpleNamespace(
        CLAIMS=(
            fig(predicate=toppled, roles=("A.1",)),
            fig(predicate=toppled, roles=("A.2",)),
            fig(predicate=less, roles=("A.3", "B.3")),
            fig(predicate=toppled, roles=("B.1-free",)),
        )
    )
    claims = adapt_module(module)
    assert [c.name for c in claims] == ["toppled[A.1]", "toppled[A.2]", "less"]
    assert claims[0].description == "The light box falls."
    ev = evaluate_point(claims, {"A.1": {"box_toppled": True}, "A.3": {"f": 100.0}, "B.3": {"f": 10.0}})
    assert ev["toppled[A.1]"] == (True, {"box_toppled == True": 1.0})
    assert ev["toppled[A.2]"] is None
    assert ev["less"] == (True, {"ratio <= 0.25": 0.1})
