"""dialcal.sim — see docs/design.md."""
