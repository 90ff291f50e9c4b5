//! Without the `opencl` feature: the same names as the OpenCL side, so that
//! every caller builds unchanged, and no platform is ever found. [`probe`]
//! reports none, [`devices`] is empty, [`Runtime::new`] fails with
//! [`ClError::NoPlatform`]; a [`Runtime`] and the stages built on it cannot
//! exist (they hold an uninhabited field), so their methods are unreachable.

use crate::{ClError, DeviceInfo};

/// No value of it exists.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Never {}

/// No platform: 0.
pub fn probe() -> u32 {
    0
}

/// No device.
pub fn devices() -> Vec<DeviceInfo> {
    Vec::new()
}

/// An OpenCL device; without the `opencl` feature there is none.
pub struct Runtime {
    pub info: DeviceInfo,
    pub(crate) never: Never,
}

impl Runtime {
    /// [`ClError::Disabled`]: pss was built without OpenCL.
    pub fn new(_filter: Option<&str>) -> Result<Runtime, ClError> {
        Err(ClError::Disabled)
    }

    /// [`ClError::Disabled`].
    pub fn all() -> Result<Vec<Runtime>, ClError> {
        Err(ClError::Disabled)
    }

    pub fn compile(&self, _src: &str) -> Result<(), ClError> {
        match self.never {}
    }

    pub fn portable(&self) -> Result<Runtime, ClError> {
        match self.never {}
    }
}

/// The kernel wrappers' names and shapes (`stages.rs` with OpenCL).
pub mod stages {
    use super::Never;
    use crate::{ClError, Runtime};
    use pss_core::candidates::Candidates;
    use pss_core::{CloudParams, Params, RenderParams};
    use std::marker::PhantomData;

    pub const CHUNK: usize = 1 << 16;

    type Items<'a> = &'a [[f32; 4]];
    type ItemsMut<'a> = &'a mut [[f32; 4]];

    pub struct VolumeStages<'r>(Never, PhantomData<&'r Runtime>);

    impl<'r> VolumeStages<'r> {
        pub fn new(rt: &'r Runtime, _: &Params, _: &Candidates) -> Result<Self, ClError> {
            match rt.never {}
        }
        pub fn predictor(
            &self,
            _: Items,
            _: Items,
            _: ItemsMut,
            _: ItemsMut,
        ) -> Result<(), ClError> {
            match self.0 {}
        }
        pub fn corrector(
            &self,
            _: Items,
            _: Items,
            _: ItemsMut,
            _: ItemsMut,
        ) -> Result<(), ClError> {
            match self.0 {}
        }
    }

    pub struct RefineStage<'r>(Never, PhantomData<&'r Runtime>);

    impl<'r> RefineStage<'r> {
        pub fn new(
            rt: &'r Runtime,
            _: &Params,
            _: &[f32],
            _: f32,
            _: f32,
            _: pss_core::cpu::refine::Edge,
        ) -> Result<Self, ClError> {
            match rt.never {}
        }
        pub fn refine(&self, _: Items, _: Items, _: ItemsMut, _: ItemsMut) -> Result<(), ClError> {
            match self.0 {}
        }
    }

    pub struct CloudStages<'r>(Never, PhantomData<&'r Runtime>);

    impl<'r> CloudStages<'r> {
        pub fn new(
            rt: &'r Runtime,
            _: &CloudParams,
            _: &[f32],
            _: &[u32],
        ) -> Result<Self, ClError> {
            match rt.never {}
        }
        pub fn project(&self, _: Items, _: Items, _: ItemsMut, _: ItemsMut) -> Result<(), ClError> {
            match self.0 {}
        }
    }

    pub struct RenderStages<'r>(Never, PhantomData<&'r Runtime>);

    impl<'r> RenderStages<'r> {
        #[allow(clippy::too_many_arguments)]
        pub fn new(
            rt: &'r Runtime,
            _: &[CloudParams],
            _: &[f32],
            _: &[u32],
            _: &[u32],
            _: &[u32],
            _: &[f32],
            _: &[u32],
        ) -> Result<Self, ClError> {
            match rt.never {}
        }
        pub fn point_frame(&self, _: Items) -> Result<pss_core::Float4Pair, ClError> {
            match self.0 {}
        }
        pub fn set_frames(&self, _: Items, _: Items) -> Result<(), ClError> {
            match self.0 {}
        }
        pub fn set_view(&self, _: &RenderParams) -> Result<(), ClError> {
            match self.0 {}
        }
        pub fn render(
            &self,
            _: u32,
            _: &mut [u32],
            _: ItemsMut,
            _: ItemsMut,
        ) -> Result<(), ClError> {
            match self.0 {}
        }
    }

    pub struct VolumeCast<'r>(Never, PhantomData<&'r Runtime>);

    impl<'r> VolumeCast<'r> {
        #[allow(clippy::too_many_arguments)]
        pub fn new(
            rt: &'r Runtime,
            _: &Params,
            _: &Params,
            _: &[f32],
            _: &Candidates,
            _: f32,
            _: f32,
            _: f32,
        ) -> Result<Self, ClError> {
            match rt.never {}
        }
        pub fn set_view(&self, _: &RenderParams) -> Result<(), ClError> {
            match self.0 {}
        }
        pub fn raycast(
            &self,
            _: u32,
            _: &mut [u32],
            _: ItemsMut,
            _: ItemsMut,
        ) -> Result<(), ClError> {
            match self.0 {}
        }
    }

    #[allow(clippy::type_complexity)]
    pub fn build_grid(
        rt: &Runtime,
        _: &CloudParams,
        _: Items,
    ) -> Result<(Vec<u32>, Vec<[f32; 4]>), ClError> {
        match rt.never {}
    }

    pub fn layout<const N: usize>(rt: &Runtime, _: &str) -> Result<[i32; N], ClError> {
        match rt.never {}
    }

    pub fn fma_peak(rt: &Runtime, _: usize, _: u32) -> Result<(Vec<[f32; 4]>, f64), ClError> {
        match rt.never {}
    }

    pub fn math_probe(rt: &Runtime, _: &Params, _: &[f32]) -> Result<Vec<f32>, ClError> {
        match rt.never {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn without_opencl_there_is_no_platform() {
        assert_eq!(probe(), 0);
        assert!(devices().is_empty());
        assert!(matches!(Runtime::new(None), Err(ClError::Disabled)));
        assert!(matches!(Runtime::all(), Err(ClError::Disabled)));
        assert!(!crate::ENABLED);
    }
}
