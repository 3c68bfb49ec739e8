# Reliability tests (hostile input, injected faults, disk full): see the tests in this folder.
