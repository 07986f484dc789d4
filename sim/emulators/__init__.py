"""Wire-level device emulators (pty serial indicator, virtual-CAN controller)."""
