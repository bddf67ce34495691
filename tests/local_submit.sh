#!/bin/sh
# A stand-in for a cluster's submit command (qsub, sbatch, bsub), for the generic cluster
# executor's test: it records the submission, starts the job script as a local background process
# and prints that process's id as the job id, as a scheduler would print its own.
#   usage: local_submit.sh LEDGER RULE JOBSCRIPT
ledger="$1"
rule="$2"
jobscript="$3"
nohup sh "$jobscript" > "$ledger.$rule.$$.out" 2>&1 &
echo "$rule $!" >> "$ledger"
echo $!
