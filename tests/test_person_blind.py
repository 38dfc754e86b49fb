"""Strategy-blindness: nothing in the person, their behaviour or the trial analysis can know
which strategy runs or what the controller's deadband zone is."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np

from balancebot.core.profiles import DzSection, RobotProfile
from balancebot.sim.plant import Plant
from balancebot.sim.population import draw_population

PACKAGE = Path(__file__).resolve().parents[1] / "balancebot"
SIM_PERSON = (
    "person.py",
    "person_params.py",
    "body_kinematics.py",
    "behaviour.py",
    "population.py",
)
PERSON = [*(PACKAGE / "sim" / name for name in SIM_PERSON), PACKAGE / "core" / "anthropometry.py"]
TRIALS = PACKAGE / "analysis" / "trials.py"  # reads the logged DZ state, never the strategy
STRATEGY_WORDS = {"strategy", "strategies", "fsa", "mba", "hwa", "transparent"}


def _names(tree: ast.AST) -> set[str]:
    """Identifiers, attribute names, imported modules and string constants (docstrings
    excluded) of a module, lower case, split at underscores and dots."""
    found: set[str] = set()
    docstrings = {
        id(node.body[0].value)
        for node in ast.walk(tree)
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef)
        and node.body
        and isinstance(node.body[0], ast.Expr)
        and isinstance(node.body[0].value, ast.Constant)
    }
    for node in ast.walk(tree):
        if isinstance(node, ast.Name):
            found.add(node.id)
        elif isinstance(node, ast.Attribute):
            found.add(node.attr)
        elif isinstance(node, ast.arg):
            found.add(node.arg)
        elif isinstance(node, ast.ImportFrom) and node.module:
            found.add(node.module)
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif (
            isinstance(node, ast.Constant)
            and isinstance(node.value, str)
            and id(node) not in docstrings
        ):
            found.add(node.value)
    words: set[str] = set()
    for name in found:
        words.update(w for w in name.lower().replace(".", "_").split("_") if w)
    return words


def test_the_person_and_the_trial_analysis_never_name_a_strategy_or_the_dz() -> None:
    for path in [*PERSON, TRIALS]:
        tree = ast.parse(path.read_text())
        imports = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
        assert not any(m.startswith(("balancebot.control", "balancebot.balance")) for m in imports)
        banned = STRATEGY_WORDS | ({"dz"} if path in PERSON else set())
        assert not _names(tree) & banned, path.name


def test_the_word_check_can_fail() -> None:
    tree = ast.parse("def f(robot):\n    return robot.strategy == 'mba' or dz_F\n")
    assert _names(tree) & (STRATEGY_WORDS | {"dz"}) == {"strategy", "mba", "dz"}


def _person_trace(dz: list[tuple[float, float]]) -> np.ndarray:
    vs = draw_population(0)[3]
    subject = vs.profile.model_copy(update={"dz": DzSection(polygon=dz)})
    plant = Plant(RobotProfile(), subject, vs.person, seed=4)
    try:
        plant.behaviour.start_trial(+1, 0.0)
        rows = []
        for _ in range(1500):  # 3 s: quiet stance, then the lean
            plant.robot.command(np.zeros(9))
            plant.clock.wait()
            rows.append((*plant.person.q, plant.person.ankle_torque_Nm))
        return np.array(rows)
    finally:
        plant.close()


def test_the_person_does_not_see_the_controllers_dz() -> None:
    """Two very different DZs in the subject profile, the same person: the same body."""
    narrow = [(0.0, -0.1), (0.05, -0.1), (0.05, 0.1), (0.0, 0.1)]
    wide = [(-0.05, -0.1), (0.15, -0.1), (0.15, 0.1), (-0.05, 0.1)]
    np.testing.assert_array_equal(_person_trace(narrow), _person_trace(wide))
