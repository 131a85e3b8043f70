//! The example profile shipped inside the binary: CAPTIF station 0, a chip
//! seal measured by the CAPTIF stationary laser profilometer (MIT licence,
//! `data/profiles/captif/LICENSE`).

use super::{read_profile, Profile, ReadOptions};

/// Short name of the example profile.
pub const NAME: &str = "captif-station-0";

/// The file as the device wrote it.
pub const BYTES: &[u8] =
    include_bytes!("../../../../data/profiles/captif/20211011_aylesbury_dec_station_0.dat");

/// The crop that removes the device's reference plates, m (from the
/// captif-slp reference table).
pub const CROP_M: (f64, f64) = (0.06232, 1.870388);

/// The spike threshold factor the CAPTIF device uses (ISO's default is 3).
pub const SPIKE_ALPHA: f64 = 6.0;

/// The example profile, uncropped.
pub fn profile() -> Profile {
    read_profile(BYTES, &ReadOptions::default()).expect("the shipped example profile is valid")
}

#[cfg(test)]
mod tests;
