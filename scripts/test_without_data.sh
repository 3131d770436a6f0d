#!/usr/bin/env bash
# Run the tests that use third-party data (../shared/data or $VISEME_STUDIO_DATA) with that data
# hidden, as on a fresh clone with nothing beside it: they must skip cleanly (or pass without it).
# The files are found by what they use (dataset(...) or the data fixtures of tests/conftest.py),
# so a new test that needs the data is included without listing it here.
# Usage: bash scripts/test_without_data.sh [pytest args]
set -euo pipefail
cd "$(dirname "$0")/.."
mapfile -t files < <(grep -rlE --include='test_*.py' \
  'dataset\(|shared_data_dir|\b(ict_dir|mfa_dir|espeak_mbrola_dir|animface_dir)\b' tests | sort)
if [ ${#files[@]} -eq 0 ]; then
  echo "test_without_data: no test uses the third-party data" >&2
  exit 0
fi
empty=$(mktemp -d "${TMPDIR:-/tmp}/viseme-no-data.XXXXXX")
trap 'rmdir "$empty"' EXIT
echo "test_without_data: ${#files[@]} test files with VISEME_STUDIO_DATA=$empty (empty)" >&2
VISEME_STUDIO_DATA="$empty" bash scripts/test.sh "$@" "${files[@]}"
