"""Closed-loop evaluation: episode outcomes, their aggregate with exact intervals, the typed result
``bcssn-sim eval`` writes and ``bcssn-sim report`` reads, and the tables printed from it."""
