<?xml version="1.0" encoding="UTF-8"?>
<!-- A small FMI 2.0 co-simulation FMU in C for tests/test_compiled_loop.py, built from
     mixer.c by the test: outputs that show every value and call the master made. -->
<fmiModelDescription
  fmiVersion="2.0"
  modelName="Mixer"
  guid="{6f1d2c3b-5a4e-4b7f-9c8d-0e1f2a3b4c5d}"
  description="Outputs from the instance, the step and its inputs; counts of its calls (tests only)"
  generationTool="hand-written for pipo-cosim's tests"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">
  <CoSimulation
    modelIdentifier="Mixer"
    canHandleVariableCommunicationStepSize="true"
    canBeInstantiatedOnlyOncePerProcess="false"/>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.001"/>
  <ModelVariables>
    <!-- index 1 -->
    <ScalarVariable name="u0" valueReference="0" causality="input" variability="continuous"
                    description="first input">
      <Real start="0"/>
    </ScalarVariable>
    <!-- index 2 -->
    <ScalarVariable name="u1" valueReference="1" causality="input" variability="continuous"
                    description="second input">
      <Real start="0"/>
    </ScalarVariable>
    <!-- index 3 -->
    <ScalarVariable name="ident" valueReference="2" causality="parameter" variability="fixed" initial="exact"
                    description="identifies the instance in its outputs">
      <Real start="1"/>
    </ScalarVariable>
    <!-- index 4 -->
    <ScalarVariable name="fail_at" valueReference="3" causality="parameter" variability="fixed" initial="exact"
                    description="a step starting at or after this time (s) returns fmi2Error">
      <Real start="1e9"/>
    </ScalarVariable>
    <!-- index 5 -->
    <ScalarVariable name="end_at" valueReference="4" causality="parameter" variability="fixed" initial="exact"
                    description="a step starting at or after this time (s) asks to end the simulation">
      <Real start="1e9"/>
    </ScalarVariable>
    <!-- index 6 -->
    <ScalarVariable name="log_at" valueReference="5" causality="parameter" variability="fixed" initial="exact"
                    description="the first step starting at or after this time (s) logs a message">
      <Real start="1e9"/>
    </ScalarVariable>
    <!-- index 7 -->
    <ScalarVariable name="y0" valueReference="6" causality="output" variability="continuous" initial="calculated"
                    description="ident 1e6 + round(1e6 (t + h)) + 1e-3 (u0 + 2 u1), at each step">
      <Real/>
    </ScalarVariable>
    <!-- index 8 -->
    <ScalarVariable name="y1" valueReference="7" causality="output" variability="continuous" initial="calculated"
                    description="y0 + 0.5 + h">
      <Real/>
    </ScalarVariable>
    <!-- index 9 -->
    <ScalarVariable name="sets" valueReference="8" causality="output" variability="discrete" initial="calculated"
                    description="fmi2SetReal calls on u0 or u1 before the last step">
      <Real/>
    </ScalarVariable>
    <!-- index 10 -->
    <ScalarVariable name="steps" valueReference="9" causality="output" variability="discrete" initial="calculated"
                    description="fmi2DoStep calls so far">
      <Real/>
    </ScalarVariable>
    <!-- index 11 -->
    <ScalarVariable name="gets" valueReference="10" causality="output" variability="discrete" initial="calculated"
                    description="fmi2GetReal calls on y0 or y1 before the last step">
      <Real/>
    </ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="7" dependencies=""/>
      <Unknown index="8" dependencies=""/>
      <Unknown index="9" dependencies=""/>
      <Unknown index="10" dependencies=""/>
      <Unknown index="11" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="7" dependencies=""/>
      <Unknown index="8" dependencies=""/>
      <Unknown index="9" dependencies=""/>
      <Unknown index="10" dependencies=""/>
      <Unknown index="11" dependencies=""/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
