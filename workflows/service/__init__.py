"""The recogniser service: one recogniser for every robot of a lab (`streamosr recogniser-service`)."""
