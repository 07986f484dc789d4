"""dialcal.rig — see DESIGN.md."""
