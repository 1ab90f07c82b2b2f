"""NAHACO: route planning for AGVs in multi-level warehouses."""

__version__ = "0.1.0"
