# Sourced by the bench scripts: `require TOOL...` stops the script at once, naming the Debian
# package, when a command it needs is missing (a fresh machine has neither hyperfine nor time).
require() {
  local tool
  for tool in "$@"; do
    command -v "$tool" >/dev/null && continue
    echo "$0: $tool not found (Debian: apt-get install $(basename "$tool"))" >&2
    exit 1
  done
}
