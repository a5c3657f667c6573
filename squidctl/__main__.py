from squidctl.cli import main

main()
