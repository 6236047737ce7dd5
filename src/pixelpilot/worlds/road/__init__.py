"""Road world of paper 004 (Aikins et al., CARLA driver), issue 13."""
