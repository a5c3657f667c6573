"""Model-4's fin-command protocol on top of sim/ (docs/protocol.md), in wings that import only
the wings below them: wire, links, board, client, ground."""
