"""Attitude estimators: the MEKF (:mod:`.mekf`). They take gyro samples and attitude (or star
vector) measurements; they import neither the simulator nor the star tracker."""
