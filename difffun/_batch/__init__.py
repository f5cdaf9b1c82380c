"""Scenario sweeps: grids, the chunked and sharded batch engine, the result table."""
