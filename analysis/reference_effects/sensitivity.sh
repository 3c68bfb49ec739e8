#!/bin/sh
# integrator sensitivity checks for the clamp (non-smooth RHS)
P=/usr/bin/python3
echo "chosen, LSODA max_step 2.5e-4"; $P torque_gains.py run 0.03 0.01 1 4 0.1 100 --max-step 2.5e-4
echo "chosen, BDF max_step 1e-3";     $P torque_gains.py run 0.03 0.01 1 4 0.1 100 --method BDF
echo "paper, LSODA max_step 1e-4";    $P torque_gains.py paper --tf 2 --max-step 1e-4
echo "paper, BDF max_step 1e-3";      $P torque_gains.py paper --tf 2 --method BDF
