"""Physics and control models of pipo-cosim and their FMU wrappers.

Every module here except ``build`` imports only the Python standard library: the models
and the wrappers are bundled into the FMUs and run in any host that has loaded a libpython.
"""
