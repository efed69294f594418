# The simulator (issue #3) lands here: library phenopod_simulate and the `simulate` executable.
