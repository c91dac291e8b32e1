"""The pythonfmu slave script of the plant FMU (package data). Imported as rvm1.slave."""
