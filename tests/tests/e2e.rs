//! The end-to-end suite, one test binary: every module drives the built
//! `selfsense` and `selfsense-torch` executables, the independent readers
//! and writers, a real DDS publisher, a headless browser or a virtual
//! display, through the harness in `selfsense_tests`.

mod architecture;
mod cli;
mod compressed;
mod dataset;
mod demo;
mod docs;
mod experiment;
mod export;
mod fault_table;
mod gpu_check;
mod import;
mod info_foreign;
mod interop_dds;
mod interop_readers;
mod label;
mod label_store_faults;
mod label_ui;
mod model;
mod model_inputs;
mod pytorch;
mod record;
mod record_foreign;
mod reproducible;
mod rig;
mod setup;
mod setups;
mod sim_look;
mod viewer;
