"""dialcal.sim — see DESIGN.md."""
