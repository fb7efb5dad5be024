"""Suite-wide set-up."""


def pytest_configure(config):
    # Compile DeepTraffic's compiled engine once, in the process that starts the xdist workers
    # and before it does: the workers then load it from numba's cache (about a second each)
    # instead of all compiling it at once (8-14 s of CPU apiece).
    if hasattr(config, "workerinput"):  # (a worker)
        return
    from coursekit.deeptraffic import compiled

    if compiled.unavailable() is None:
        compiled.prepare()
