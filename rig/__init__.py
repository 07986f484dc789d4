"""dialcal.rig — see docs/design.md."""
