"""flexjoint dashboard: a live view of the drives on a bus in the browser (Bokeh server)."""
