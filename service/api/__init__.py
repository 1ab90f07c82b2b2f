"""HTTP wiring: the app factory, routes and error mapping. Delegates all work."""
