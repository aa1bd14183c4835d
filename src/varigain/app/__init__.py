"""The application: the command line and the jobs it runs (a run, a design, a replay)."""
