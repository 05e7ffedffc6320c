"""Performance benchmarks (render time, ...); each module has a ``run()`` returning rows and a ``__main__``."""
