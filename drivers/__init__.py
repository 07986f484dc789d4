"""dialcal.drivers — see docs/design.md."""
