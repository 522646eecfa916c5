"""The only code that touches the world: the CAN adapter, clocks, sd_notify, the control
socket and the tick recorder."""
