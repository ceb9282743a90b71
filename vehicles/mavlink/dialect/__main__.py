"""``python -m vehicles.mavlink.dialect``: generate the project dialect now (a build step) and print its path."""

from vehicles.mavlink.dialect import load, module_path

if __name__ == "__main__":
    load()
    print(module_path())
