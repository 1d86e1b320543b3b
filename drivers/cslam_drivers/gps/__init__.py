"""GNSS receivers and NMEA 0183 instruments (GPS, gyrocompasses, attitude sensors)."""
