"""core/base: the termination condition and the typed configs of the parameter table."""

from __future__ import annotations

import dataclasses
import threading
import time

import pytest

from pathcoord_ros.core.base.config import Config
from pathcoord_ros.core.base.errors import BudgetExceeded, PlanCanceled
from pathcoord_ros.core.base.params import SPECS, Params
from pathcoord_ros.core.base.termination import NEVER, Termination
from pathcoord_ros.core.coordinator.lazy import LazyConfig
from pathcoord_ros.core.coordinator.planner import PlanConfig
from pathcoord_ros.core.legs.avoidance import AvoidanceConfig
from pathcoord_ros.core.legs.executor import ExecutorConfig
from pathcoord_ros.core.legs.mga import MGAConfig
from pathcoord_ros.core.legs.rca import RCAConfig
from pathcoord_ros.core.legs.vgraph import VGraphConfig
from pathcoord_ros.core.tour.hopfield import HopfieldConfig
from pathcoord_ros.core.tour.tsp import POLISHERS, SOLVERS, TourConfig, TSPConfig

CONFIGS = (MGAConfig, RCAConfig, VGraphConfig, AvoidanceConfig, ExecutorConfig, LazyConfig, HopfieldConfig,
           TSPConfig, TourConfig, PlanConfig)


# ------------------------------------------------------------------ termination
def test_never_never_stops():
    assert not NEVER.should_stop() and NEVER.deadline is None and NEVER.remaining() == float("inf")
    NEVER.check("anywhere")
    assert Termination.after(0) is NEVER and Termination.after(None) is NEVER and Termination.at(None).deadline is None


def test_a_passed_deadline_raises_budget_exceeded_naming_where():
    stop = Termination.at(time.monotonic() - 1.0)
    assert stop.should_stop() and stop.expired and not stop.canceled and stop.remaining() == 0.0
    with pytest.raises(BudgetExceeded, match="time budget exceeded while building the graph"):
        stop.check("while building the graph")


def test_cancel_from_another_thread_stops_a_combined_condition():
    cancel = Termination.cancellable()
    stop = Termination.after(60.0) | cancel
    assert not stop.should_stop() and 59.0 < stop.remaining() <= 60.0
    t = threading.Thread(target=cancel.cancel)
    t.start()
    t.join()
    assert stop.should_stop() and stop.canceled and stop.remaining() == 0.0
    with pytest.raises(PlanCanceled, match="canceled during the tour search"):
        stop.check("during the tour search")


def test_combined_deadlines_keep_the_earliest_and_cancel_reaches_every_part():
    a, b = Termination.at(100.0), Termination.at(50.0)
    assert (a | b).deadline == 50.0 and (b | a).deadline == 50.0 and (a | NEVER).deadline == 100.0
    c1, c2 = Termination.cancellable(), Termination.cancellable()
    both = c1 | c2
    both.cancel()
    assert c1.canceled and c2.canceled
    with pytest.raises(ValueError, match="cannot be canceled"):
        a.cancel()
    with pytest.raises(ValueError):
        Termination(float("nan"))


# ------------------------------------------------------------------ typed configs
@pytest.mark.parametrize("cls", CONFIGS, ids=lambda c: c.__name__)
def test_every_config_field_is_a_parameter_of_its_type(cls: type[Config]):
    for f in dataclasses.fields(cls):
        spec = SPECS.get(cls.parameter(f.name))
        assert spec is not None, f"{cls.__name__}.{f.name}: no parameter {cls.parameter(f.name)!r}"
        assert f.type == spec.type.__name__, f"{cls.__name__}.{f.name}: {f.type} vs {spec.type.__name__}"
        assert f.default == spec.default, f"{cls.__name__}.{f.name}: default {f.default!r} vs {spec.default!r}"


def test_a_config_is_built_once_per_params_and_reads_its_values():
    p = Params({"mga.population": 33, "tsp.polish": "2opt"})
    assert p.config(MGAConfig) is p.config(MGAConfig)
    assert p.config(MGAConfig).population == 33 and p.config(TSPConfig).polish == "2opt"
    assert p.with_values({"mga.population": 40}).config(MGAConfig).population == 40
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.config(MGAConfig).population = 1  # type: ignore[misc]


def test_the_solver_registries_are_the_parameters_choices():
    assert tuple(SOLVERS) == SPECS["tsp.solver"].choices
    assert tuple(POLISHERS) == SPECS["tsp.polish"].choices
