"""The ground station's panels, each a widget that reads the vehicle's state and posts messages up."""
