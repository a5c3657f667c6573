"""Floor 2, the board: its core and runtime (`board serve`), the emulator (`board emulate`),
its sensors and its servo drivers."""
