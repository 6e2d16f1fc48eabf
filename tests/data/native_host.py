"""A host process for the native-exit tests: load FMUs, step them, free them, exit.

usage: native_host.py MODE FMU...
  fmpy   the bare fmpy calls (instantiate, one step, free: fmpy unloads the library)
  master this project's FmuInstance (``orchestrator.cosim.fmu_access``)
  simulate  ``fmpy.simulate_fmu`` of each FMU, as a plain fmpy script would
"""
import sys
import tempfile

from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Slave


def bare_fmpy(path):
    md = read_model_description(path)
    with tempfile.TemporaryDirectory(prefix="native-host-") as tmp:      # removed once the instance is freed
        slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(path, tmp),
                          modelIdentifier=md.coSimulation.modelIdentifier, instanceName="a")
        slave.instantiate()
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        slave.doStep(0.0, 0.01)
        slave.terminate()
        slave.freeInstance()


def master(path):
    from orchestrator.cosim.fmu_access import FmuInstance, open_fmu, install_pythonfmu_guard
    install_pythonfmu_guard()
    loaded = open_fmu(path)
    inst = FmuInstance("a", loaded)
    inst.instantiate()
    inst.initialize({}, 0.0, 1.0)
    inst.do_step(0.0, 0.01)
    inst.close()
    loaded.close()


if __name__ == "__main__":
    run = {"fmpy": bare_fmpy, "master": master, "simulate": lambda p: simulate_fmu(p, stop_time=0.02)}[sys.argv[1]]
    for fmu in sys.argv[2:]:
        run(fmu)
    print("done")
