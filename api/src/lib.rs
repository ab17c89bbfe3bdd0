//! Wire types shared by the server, its command line and the front-end.
