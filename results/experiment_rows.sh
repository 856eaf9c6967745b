# Sourced by the record scripts under results/ that run rows of `python -m sims.experiments` into
# a table's own folder. Needs PY and WORKERS set.
#
# rows OUT ARGS... -- ROW...: run those rows of the table in OUT with the settings ARGS (resumable:
# an interrupted run started again keeps the episodes it logged and runs only those still stale
# or missing), then write OUT's whole table again from its log (--no-run --keep-stale), so that
# it holds the new rows beside the older ones, which it lists as stale ("stale" in table.json).
rows() {
  local out=$1; shift
  local args=()
  while [[ $1 != -- ]]; do args+=("$1"); shift; done
  shift
  "$PY" -m sims.experiments "${args[@]}" --rows "$@" --workers "$WORKERS" --rerun-stale --order rows \
      --out "$out"
  "$PY" -m sims.experiments "${args[@]}" --no-run --keep-stale --out "$out"
}
