"""Pictures of falls: replay of a table row (replay.py), MuJoCo renders (render.py), plots of
tables and searches (plots.py).  Above the engine; nothing below imports it."""
