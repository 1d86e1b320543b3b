"""Laser scanners: SICK LMS1xx/LMS5xx/TiM (SOPAS CoLa-A and CoLa-B), Velodyne VLP-16/HDL-32E."""
