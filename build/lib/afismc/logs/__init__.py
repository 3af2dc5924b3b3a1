"""Logs of a run: the MCAP record and the Rerun recording."""
