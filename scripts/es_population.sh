#!/usr/bin/env bash
# ES population sizes at the paper's budget (issue: faithful ES protocol). Tuning seeds only
# (101, 102: never reported), SCN-16 and MLP-64, HalfCheetah-v5 and Hopper-v5, 2M env steps,
# one sweep per population size into OUT/pop-N. Usage: [POLICIES="scn-16"] \
#   scripts/es_population.sh OUT [SIZES...]
set -euo pipefail
out=${1:?usage: scripts/es_population.sh OUT [SIZES...]}
shift
sizes=("${@:-60 120 240}")
scn=(python -m scn.cli)
[ -n "${SCN:-}" ] && scn=("$SCN")
for n in ${sizes[@]}; do
  "${scn[@]}" sweep --algos es --envs HalfCheetah-v5 Hopper-v5 --policies ${POLICIES:-scn-16 mlp-64} \
    --seeds 101 --budget 2000000 --es.population "$n" --workers 1 --out "$out/pop-$n" \
    --name "es-population-$n"
done
