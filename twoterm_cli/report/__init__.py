"""Reports: the paper's tables and frontier figures, read from the results store."""

from .data import ArmData, load_arms
from .tables import TableData, build_report, command_tables

__all__ = ["ArmData", "TableData", "build_report", "command_tables", "load_arms"]
