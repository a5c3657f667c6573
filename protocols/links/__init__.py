"""Floor 1, byte links: serial, TCP, UDP and loop links, the board's TCP server, the ground
station link schemes -- the only wing that opens sockets."""
