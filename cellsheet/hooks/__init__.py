"""Hook specifications, the rule base class and the plugin manager helpers."""

from .hookspecs import hookimpl, hookspec
from .manager import ENTRY_POINT_GROUP, available_rules
from .rule import Rule

__all__ = ["hookimpl", "hookspec", "Rule", "available_rules", "ENTRY_POINT_GROUP"]
