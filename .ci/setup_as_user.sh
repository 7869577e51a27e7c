#!/usr/bin/env bash
# The README's setup as a student meets it: a throwaway ordinary user, a fresh copy of the tree that
# it owns, `bash scripts/setup_env.sh` with the rendering packages present (must pass, no package
# manager run) and with rendering broken (must fail with the packages named). Needs root, to make
# the user; CI runs it after the test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
[ "$(id -u)" = 0 ] || { echo "setup_as_user.sh makes a throwaway user: run it as root" >&2; exit 1; }

user=minivista-student
id -u "$user" >/dev/null 2>&1 || useradd --create-home --shell /bin/bash "$user"
home=$(getent passwd "$user" | cut -d: -f6)
tree=$home/minivista
rm -rf "$tree"
mkdir -p "$tree"
git ls-files -z --cached --others --exclude-standard | xargs -0 tar -cf - | tar -xf - -C "$tree"  # what a clone holds
chown -R "$user:" "$tree"

# A fake apt-get first on PATH records every call: the script must not reach for it when nothing is missing.
fake_bin=$(mktemp -d)
apt_log=$fake_bin/apt-get.log
printf '#!/bin/sh\necho "$@" >>%s\n' "$apt_log" >"$fake_bin/apt-get"
chmod 755 "$fake_bin" "$fake_bin/apt-get"

# The machine's pip settings (where its wheels lie) pass through; nothing else of root's environment does.
pip_settings=()
while IFS= read -r line; do pip_settings+=("$line"); done < <(env | grep '^PIP_' || true)
as_user() {  # $@: a command, run in the user's tree as the user, with a plain login's environment
  setpriv --reuid="$user" --regid="$user" --init-groups \
    env -i HOME="$home" USER="$user" LOGNAME="$user" PATH="$fake_bin:/usr/local/bin:/usr/bin:/bin" "${pip_settings[@]}" \
    bash -c 'cd "$0" && "$@"' "$tree" "$@"
}

passed=0 failed=0
verdict() {  # $1: what was checked, $2: 0 when it held
  if [ "$2" = 0 ]; then passed=$((passed + 1)); echo "PASS $1"; else failed=$((failed + 1)); echo "FAIL $1"; fi
}
log=$(mktemp)

start=$SECONDS
as_user bash scripts/setup_env.sh >"$log" 2>&1 && status=0 || status=$?
cat "$log"
echo "setup as $user: exit $status in $((SECONDS - start)) s"
verdict "setup_env.sh as an ordinary user succeeds" "$status"
grep -q "headless rendering works" "$log"; verdict "the user's setup rendered" $?
[ ! -e "$apt_log" ]; verdict "no package manager ran for the user" $?

as_user .venv/bin/python -m pytest -q -p no:cacheprovider tests/test_render.py >"$log" 2>&1 && status=0 || status=$?
tail -n 3 "$log"
verdict "the renderer's tests pass as the user" "$status"

# Rendering broken (Mesa's drivers pointed nowhere): the user is told which packages to install.
as_user env LIBGL_DRIVERS_PATH=/nonexistent bash scripts/setup_env.sh >"$log" 2>&1 && status=0 || status=$?
tail -n 2 "$log"
[ "$status" = 1 ]; verdict "broken rendering fails the user's setup (exit $status)" $?
grep -q "headless rendering does not work here" "$log"; verdict "the user is told that rendering does not work" $?
grep -q "sudo apt-get install libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri" "$log"; verdict "the user is told what to install" $?
[ ! -e "$apt_log" ]; verdict "no package manager ran for the user" $?

# As root: nothing is installed when rendering works; the packages are asked for when it does not.
PATH="$fake_bin:$PATH" bash "$tree/scripts/setup_env.sh" >"$log" 2>&1 && status=0 || status=$?
verdict "setup_env.sh as root succeeds" "$status"
[ ! -e "$apt_log" ]; verdict "no package manager ran for root with nothing missing" $?
PATH="$fake_bin:$PATH" LIBGL_DRIVERS_PATH=/nonexistent bash "$tree/scripts/setup_env.sh" >"$log" 2>&1 && status=0 || status=$?
[ "$status" = 1 ]; verdict "root's setup still fails when installing did not mend rendering (exit $status)" $?
grep -q "install -y -qq libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri" "$apt_log" 2>/dev/null
verdict "root's setup installed the rendering packages" $?

rm -rf "$fake_bin" "$log"
echo "$passed passed, $failed failed"
[ "$failed" = 0 ]
