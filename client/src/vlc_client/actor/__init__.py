"""vlc-actor: SAC on Meta-World with rewards from the bus (needs the `actor` and `sim` extras)."""
