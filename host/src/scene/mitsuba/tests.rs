//! Tests of the Mitsuba loader.
use super::*;
