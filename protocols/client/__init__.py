"""Floor 3, the board's client: one Vehicle interface over every board, conformance, shutdown."""
