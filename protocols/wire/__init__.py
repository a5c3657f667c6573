"""Floor 0, the wire: messages declared once, the MAVLink 2 dialect and codec, frame conversions."""
