"""The simulated vehicle's physics: rigid-body dynamics with motors (:mod:`.dynamics`), the battery
(:mod:`.battery`) and the disturbances pushed on it (:mod:`.disturbances`)."""
