from m2.cli import main

main()
