"""The trial database: runs, towers, pushes, samples, models and games, through SQLAlchemy."""
