"""C sources of the native plant FMU (package data; see README.md). Imported as rvm1.native_c."""
