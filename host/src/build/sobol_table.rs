//! Flat Sobol direction table for the arena: 32 `u32` per dimension, the
//! layout [`phitrace_shared::sobol::sobol`] reads.
//!
//! Dimension 0 is van der Corput; dimension `k >= 1` expands row `k - 1` of
//! Joe and Kuo's `new-joe-kuo-6.21201` file, embedded in the `sobol` crate
//! (see [`phitrace_shared::sobol`] for the reference and licence). Parsing
//! and expanding the whole file takes tens of milliseconds, so the full
//! 21201-dimension table is built once per process and sliced from.
//!
//! The table is data only: it must not depend on the machine, the bounce
//! count beyond how many dimensions it covers, or which parameter file was
//! read. The tests below check the first and the last dimension against
//! published direction numbers, the files against each other, and the
//! limits; the arena checks every tabulated point against these directions
//! on decode.

use std::sync::OnceLock;

use phitrace_shared::sobol::{
    dimensions_for_bounces, direction_numbers, van_der_corput_directions, SobolError, MAX_BOUNCES, MAX_DIMENSIONS,
    SOBOL_BITS,
};

/// Why a direction table cannot be built.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SobolTableError {
    /// Requested dimension count is 0 or above [`MAX_DIMENSIONS`].
    #[error(
        "{dims} Sobol dimensions requested; the Joe-Kuo table has 1 to {} \
         (at most {} bounces at 4 + 8 dimensions per bounce)",
        MAX_DIMENSIONS,
        MAX_BOUNCES
    )]
    Dimensions { dims: u32 },
    /// Requested bounce count is above [`MAX_BOUNCES`].
    #[error(
        "max bounces {max_bounces} exceeds the Sobol table's limit of {} \
         ({} dimensions = 4 + 8 per bounce)",
        MAX_BOUNCES,
        MAX_DIMENSIONS
    )]
    Bounces { max_bounces: u32 },
    /// A row of the embedded Joe-Kuo file does not expand (corrupt data).
    #[error("Joe-Kuo row of Sobol dimension {dim} is invalid")]
    Row {
        dim: u32,
        #[source]
        source: SobolError,
    },
}

/// The Joe-Kuo parameter files the `sobol` crate embeds: 100, 1000 and 21201
/// dimensions. The shorter files are prefixes of the longest (a test checks
/// it), so the table a render uses never depends on which one was read; the
/// smallest that covers the request is decompressed, since reading the
/// 21201-dimension file costs tens of milliseconds.
#[derive(Clone, Copy)]
enum Params {
    Minimal,
    Standard,
    Extended,
}

impl Params {
    fn dimensions(self) -> u32 {
        match self {
            Params::Minimal => 100,
            Params::Standard => 1000,
            Params::Extended => MAX_DIMENSIONS,
        }
    }

    fn covering(dims: u32) -> Params {
        [Params::Minimal, Params::Standard].into_iter().find(|p| dims <= p.dimensions()).unwrap_or(Params::Extended)
    }
}

/// The direction numbers of every dimension of one parameter file, computed once.
fn table(params: Params) -> Result<&'static [u32], SobolTableError> {
    static TABLES: [OnceLock<Result<Vec<u32>, SobolTableError>>; 3] =
        [OnceLock::new(), OnceLock::new(), OnceLock::new()];
    TABLES[params as usize]
        .get_or_init(|| {
            let rows = match params {
                Params::Minimal => sobol::params::JoeKuoD6::minimal(),
                Params::Standard => sobol::params::JoeKuoD6::standard(),
                Params::Extended => sobol::params::JoeKuoD6::extended(),
            };
            let mut table = Vec::with_capacity(params.dimensions() as usize * SOBOL_BITS);
            table.extend(van_der_corput_directions());
            for (dim, row) in (1..).zip(&rows.dim_params) {
                let v = direction_numbers(row.m.len() as u32, row.a, &row.m)
                    .map_err(|source| SobolTableError::Row { dim, source })?;
                table.extend(v);
            }
            Ok(table)
        })
        .as_deref()
        .map_err(Clone::clone)
}

pub fn sobol_directions(dims: u32) -> Result<Vec<u32>, SobolTableError> {
    let too_many = SobolTableError::Dimensions { dims };
    if dims == 0 || dims > MAX_DIMENSIONS {
        return Err(too_many);
    }
    table(Params::covering(dims))?.get(..dims as usize * SOBOL_BITS).map(<[u32]>::to_vec).ok_or(too_many)
}

/// Direction table for paths of up to `max_bounces` bounces
/// ([`dimensions_for_bounces`] dimensions), `max_bounces <= MAX_BOUNCES`.
pub fn directions_for_bounces(max_bounces: u32) -> Result<Vec<u32>, SobolTableError> {
    if max_bounces > MAX_BOUNCES {
        return Err(SobolTableError::Bounces { max_bounces });
    }
    sobol_directions(dimensions_for_bounces(max_bounces))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_for_eight_bounces() {
        let t = directions_for_bounces(8).unwrap();
        assert_eq!(t.len(), 68 * SOBOL_BITS);
        assert_eq!(t, sobol_directions(68).unwrap());
        assert_eq!(t[..32], van_der_corput_directions());
        assert_eq!(t[32..64], direction_numbers(1, 0, &[1]).unwrap());
        let published = [0x8000_0000, 0xc000_0000, 0xa000_0000, 0xf000_0000, 0x8800_0000];
        assert_eq!(t[32..37], published);
    }

    #[test]
    fn shorter_parameter_files_are_prefixes_of_the_longest() {
        let full = table(Params::Extended).unwrap();
        for p in [Params::Minimal, Params::Standard] {
            let t = table(p).unwrap();
            assert_eq!(t.len(), p.dimensions() as usize * SOBOL_BITS);
            assert_eq!(t, &full[..t.len()]);
        }
    }

    #[test]
    fn last_dimension_is_computed() {
        let t = sobol_directions(MAX_DIMENSIONS).unwrap();
        assert_eq!(t.len(), 21201 * SOBOL_BITS);
        let last = &t[21200 * SOBOL_BITS..];
        assert_eq!(last[0], 0x8000_0000);
        // Row 21201 of new-joe-kuo-6.21201.
        let m = [1, 1, 7, 11, 15, 7, 37, 239, 337, 245, 1557, 3681, 7357, 9639, 27367, 26869, 114603, 86317];
        assert_eq!(last, direction_numbers(18, 131059, &m).unwrap());
        assert!(directions_for_bounces(MAX_BOUNCES).is_ok());
    }

    #[test]
    fn limits_are_errors() {
        let err = directions_for_bounces(2650).unwrap_err();
        assert_eq!(err, SobolTableError::Bounces { max_bounces: 2650 });
        assert_eq!(
            err.to_string(),
            "max bounces 2650 exceeds the Sobol table's limit of 2649 \
             (21201 dimensions = 4 + 8 per bounce)"
        );
        for dims in [0, MAX_DIMENSIONS + 1] {
            assert_eq!(sobol_directions(dims), Err(SobolTableError::Dimensions { dims }));
        }
        assert_eq!(
            sobol_directions(21202).unwrap_err().to_string(),
            "21202 Sobol dimensions requested; the Joe-Kuo table has 1 to 21201 \
             (at most 2649 bounces at 4 + 8 dimensions per bounce)"
        );
    }
}
