"""Suite-wide set-up."""


def pytest_configure(config):
    # Compile DeepTraffic's compiled engine once, in the process that starts the xdist workers
    # and before it does: the workers then load it from numba's cache (about a second each)
    # instead of all compiling it at once (about 8 s of CPU apiece on an idle machine).
    if hasattr(config, "workerinput"):  # (a worker)
        return
    from coursekit.deeptraffic import compiled

    if compiled.unavailable() is None:
        compiled.prepare()
