"""Command line entry point (trainer not landed yet)."""

if __name__ == "__main__":
    print("not yet: the trainer is being built")
