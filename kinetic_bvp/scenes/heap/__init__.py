"""The heap scene: the algebraic theory of heap flows between frictional sidewalls (the paper's
Sec. 5, Fig. 3): :mod:`theory` and its figure, :mod:`figures`."""
