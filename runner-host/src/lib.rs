//! Host runner of sccn: tract backend and the sccn CLI.
