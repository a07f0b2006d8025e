"""LeRobot datasets: read (format v3.0, no LeRobot needed) and annotated with the critic's rewards."""
