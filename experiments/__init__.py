"""Paper experiments, apart from the daemon: seed 000's paper mode (controller torques straight
into the dynamic model, no protocol) and seed 001's RMSE gain sweep. The benchmarks and the
paper-results documents are generated from here.
"""
