"""The seeded synthetic feature table of the recogniser's tests (package code: its examples)."""

from streamosr_haptics.operators.recognition.examples import rows, table

__all__ = ["rows", "table"]
