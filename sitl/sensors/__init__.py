"""The simulated sensors: the suite sampled from the plant (:mod:`.suite`) with its noise profiles
(:mod:`.noise`), and the real paths a vehicle reads them by: an IIO tree (:mod:`.iio_tree`), NMEA to
a gpsd (:mod:`.nmea_log`, :mod:`.real_paths`)."""
