"""dialcal.drivers — see DESIGN.md."""
