"""Model-4 as numbers: the ground floor of squidctl (docs/design.md §1), in wings that import
only the wings below them -- core, model, control, runs, then ident and operator, plots on top."""
