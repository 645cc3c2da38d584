"""The live side: the `streamosr live` worker, its pipeline spec and log, the router, simulated robots."""
