"""What a user runs: the command line, the viewers, the report, the bench and the peer."""
