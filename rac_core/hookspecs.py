"""Hook specifications: how a plugin adds robots, world models, costs, planners and tasks to rac.

A plugin is a module (or object) with functions decorated by :data:`hookimpl`, exposed through an
entry point in the ``rac`` group::

    [project.entry-points.rac]
    my_plugin = "my_package"

Each hook receives a ``register`` callback (:class:`rac_core.registry.Register`)::

    register(name, ConfigModel, factory, description="...")

where ``ConfigModel`` subclasses :class:`rac_core.ComponentConfig` and ``factory(config, context)``
returns the component. Every hook is optional; implement the ones your plugin needs.
"""

from __future__ import annotations

import pluggy

from rac_core.registry import Register

__all__ = ["PROJECT", "hookspec", "hookimpl"]

PROJECT = "rac"
hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)


@hookspec
def rac_register_robots(register: Register) -> None:
    """Register robot kinds (:class:`rac_core.RobotModel` factories).

    :param register: call ``register(name, config_model, factory, description=...)`` once per robot.
    """


@hookspec
def rac_register_world_models(register: Register) -> None:
    """Register world model kinds (:class:`rac_core.WorldModel` factories).

    :param register: call ``register(name, config_model, factory, description=...)`` once per kind.
    """


@hookspec
def rac_register_costs(register: Register) -> None:
    """Register cost kinds (:class:`rac_core.Cost` factories).

    :param register: call ``register(name, config_model, factory, description=...)`` once per kind.
    """


@hookspec
def rac_register_planners(register: Register) -> None:
    """Register planner kinds (:class:`rac_core.Planner` factories).

    :param register: call ``register(name, config_model, factory, description=...)`` once per kind.
    """


@hookspec
def rac_register_tasks(register: Register) -> None:
    """Register task kinds (:class:`rac_core.sim.tasks.Task` factories: the episodes ``rac control`` runs).

    :param register: call ``register(name, config_model, factory, description=...)`` once per task.
    """
