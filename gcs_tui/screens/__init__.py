"""The ground station's screens: Fly (the thesis's panels), Parameters, Plots, and the confirmation dialog."""
