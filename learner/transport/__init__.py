"""The learner's sockets and threads: trajectory receiver, batch assembly, control server, unroll accounting."""
