#!/usr/bin/env bash
# Lists the imports between the core's top-level modules (src/<module>.rs or
# src/<module>/) and fails if they form a cycle. Test code (a `#[cfg(test)]`
# module at the end of a file, tests.rs, proptests.rs) and comments are not
# counted: a test may use any module.
#
#   scripts/check-imports.sh        the edges "from to", then "no import cycle" or the cycle
set -euo pipefail
cd "$(dirname "$0")/../src"

edges=$(
  for f in $(find . -name '*.rs' ! -name tests.rs ! -name proptests.rs ! -path './bin/*' | sort); do
    mod=${f#./}
    mod=${mod%%/*}
    mod=${mod%.rs}
    [ "$mod" = lib ] && continue
    awk '/^#\[cfg\((all\()?test/ { exit } /^[[:space:]]*\/\// { next } { print }' "$f" |
      grep -oE 'crate::[a-z_]+' | sed 's/crate:://' | sort -u |
      while read -r to; do
        [ -e "$to.rs" ] || [ -d "$to" ] || continue
        [ "$to" != "$mod" ] && echo "$mod $to"
      done
  done | sort -u
)
echo "$edges"
if ! out=$(echo "$edges" | tsort 2>&1 >/dev/null) || [ -n "$out" ]; then
  echo "check-imports: import cycle between modules:" >&2
  echo "$out" >&2
  exit 1
fi
echo "check-imports: no import cycle between the top-level modules"
