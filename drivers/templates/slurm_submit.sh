#!/bin/bash
# Submit the array, then the collect step once every task has ended (whatever its result).
set -euo pipefail
jid=$(sbatch --parsable @SDIR@/job.sh)
sbatch --dependency=afterany:${jid%%;*} @SDIR@/collect.sh
echo "submitted array $jid and its collect step"
