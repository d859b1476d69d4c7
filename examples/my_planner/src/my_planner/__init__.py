"""An example bcssn-sim planner plug-in (see README.md beside pyproject.toml)."""
