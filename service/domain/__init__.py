"""Warehouse graph, cargo and the cost model (Eq. 6-10). No HTTP here."""
