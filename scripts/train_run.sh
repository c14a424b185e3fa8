# Sourced by the experiment scripts. train_run ROUTE DIR ARGS...: `$DLEPVT train` of ROUTE
# with `$CONFIG` into DIR (log: DIR.log), unless DIR holds a finished run (metrics.json);
# an interrupted run is resumed from its checkpoint.
train_run() {
  local route=$1 dir=$2
  shift 2
  [ -f "$dir/metrics.json" ] && return 0
  mkdir -p "$(dirname "$dir")"
  echo "$(date -u +%FT%TZ) train $route $dir $*" >&2
  $DLEPVT train --route "$route" --config "$CONFIG" --out "$dir" --resume "$@" >> "$dir.log" 2>&1
}
