# Sourced by tools/demo.sh and tools/test.sh: the one .venv of the checkout, with the package
# installed editable (both scripts the same way, so either may run first, and again).
#   venv_install [extra]     # extra: "test" for the test dependencies
venv_install() {
  python3 -m venv .venv
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -e ".${1:+[$1]}"
  # A folder tube_modal_ros/ left in site-packages by an earlier non-editable install (files
  # pip did not record, such as caches, survive its uninstall) is a namespace portion that
  # shadows the editable package: remove it. An editable install has no such folder.
  local site
  site=$(.venv/bin/python -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
  if [ -d "$site/tube_modal_ros" ] && [ ! -f "$site/tube_modal_ros/__init__.py" ]; then
    rm -rf "$site/tube_modal_ros"
  fi
}
