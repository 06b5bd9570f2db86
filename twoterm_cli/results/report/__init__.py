"""Reports: the paper's tables and frontier figures, read from the results store."""

from .analyses import analyses as _analyses
from .data import ArmData, load_arms
from .tables import TableData, command_tables
from .tables import build_report as _build_report


def build_report(arms: list[ArmData], allowance_m: float, carried_allowance_m: float | None = None) -> list[TableData]:
    """Return every table the stored arms support, mirroring the paper's, with the analyses (.analyses) among them.

    The carried-objects table is scored at ``carried_allowance_m`` (default:
    the paper's 10 mm), every other table at ``allowance_m``.
    """
    return _build_report(arms, allowance_m, carried_allowance_m, analyses=_analyses)

__all__ = ["ArmData", "TableData", "build_report", "command_tables", "load_arms"]
