"""Transports to the vehicle: one module per kind behind :class:`rover_driver.links.base.Link`."""
