"""Forging records in a database: the records node, its store and reader (docs/RECORDS.md)."""
