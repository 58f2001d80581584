"""The task registry: every task, built in or plugged in, is found here by name.

The built-in tasks are registered by their systems' modules (`rlcart.systems.cartpole`,
`rlcart.systems.double_pendulum`), which `import rlcart` loads. A package outside rlcart
adds its own system and tasks through the entry point group `rlcart.tasks`: each entry
names a module (or a callable) that registers its tasks when loaded, as built-in systems
do. The entry points are loaded on the first look-up (`registered`, `get_task`, `make`), so
`rlcart.make("their_task")`, `train.py env=their_task`, `evaluate.py` and
`gymnasium.make(task.gym_id)` find them with no edit to rlcart
(docs/adding_a_system.md).
"""

from __future__ import annotations

from collections.abc import Callable
from importlib.metadata import entry_points

from rlcart.env import Env, Task
from rlcart.systems import Params

ENTRY_POINT_GROUP = "rlcart.tasks"

_REGISTRY: dict[str, Task] = {}
# Called with each task registered, e.g. to give it its Gymnasium id.
_ON_REGISTER: list[Callable[[Task], None]] = []
_entry_points_loaded = False


def register(task: Task, *, overwrite: bool = False) -> Task:
    """Add `task` to the registry under `task.name` (third-party tasks too)."""
    if not isinstance(task, Task):
        raise ValueError(f"register: {task!r} is not an rlcart.Task")
    if task.name in _REGISTRY and not overwrite:
        raise ValueError(f"task {task.name!r} is already registered; pass overwrite=True")
    _REGISTRY[task.name] = task
    for listener in _ON_REGISTER:
        listener(task)
    return task


def on_register(listener: Callable[[Task], None]) -> None:
    """Call `listener(task)` for every task registered so far and every later one (once
    per listener, however often it is given)."""
    if listener in _ON_REGISTER:
        return
    _ON_REGISTER.append(listener)
    for task in tuple(_REGISTRY.values()):
        listener(task)


def unregister(name: str) -> None:
    """Remove task `name` from the registry."""
    get_task(name)
    del _REGISTRY[name]


def load_entry_points() -> None:
    """Load the `rlcart.tasks` entry points once: each registers its tasks."""
    global _entry_points_loaded
    if _entry_points_loaded:
        return
    _entry_points_loaded = True
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        loaded = ep.load()  # importing a module runs its register(...) calls
        if callable(loaded):
            loaded()


def registered() -> tuple[str, ...]:
    """Names of all registered tasks (built in, imported and entry points), sorted."""
    load_entry_points()
    return tuple(sorted(_REGISTRY))


def get_task(name: str) -> Task:
    """The registered task called `name`; ValueError listing the valid names otherwise."""
    names = registered()
    if name not in _REGISTRY:
        raise ValueError(f"unknown task {name!r}; registered tasks are: {', '.join(names)}")
    return _REGISTRY[name]


def make(name: str, params: Params | None = None, **overrides) -> tuple[Env, Params]:
    """The env for task `name` and its parameters: the task's defaults (or `params`) with
    keyword overrides of its system's parameter fields, validated on the host.
    """
    task = get_task(name)
    return Env(task), task.system.make_params(params or task.default_params, **overrides)
