"""The six simulated tasks, modelled on the paper's Table I."""

from __future__ import annotations

from mavp.sim.tasks.base import Step, Task

TASK_NAMES = (
    "drawer_packing",
    "disassemble_and_deliver",
    "lidded_box_packing",
    "conveyor_picking",
    "dual_drawer_return",
    "bag_packing",
)


def _registry() -> dict[str, type[Task]]:
    from mavp.sim.tasks.bag_packing import BagPacking
    from mavp.sim.tasks.conveyor_picking import ConveyorPicking
    from mavp.sim.tasks.disassemble_and_deliver import DisassembleAndDeliver
    from mavp.sim.tasks.drawer_packing import DrawerPacking
    from mavp.sim.tasks.dual_drawer_return import DualDrawerReturn
    from mavp.sim.tasks.lidded_box_packing import LiddedBoxPacking

    tasks = (DrawerPacking, DisassembleAndDeliver, LiddedBoxPacking, ConveyorPicking,
             DualDrawerReturn, BagPacking)
    return {cls.name: cls for cls in tasks}


def available_tasks() -> list[str]:
    reg = _registry()
    return [n for n in TASK_NAMES if n in reg]


def get_task(name: str) -> Task:
    reg = _registry()
    if name not in reg:
        known = ", ".join(available_tasks())
        raise ValueError(f"unknown task {name!r}; available tasks: {known}")
    return reg[name]()


__all__ = ["Step", "Task", "TASK_NAMES", "available_tasks", "get_task"]
