"""The lab's edge: settings, the command line and (later) the web server, over jenga_core."""
