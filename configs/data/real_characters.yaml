# The fixed split of the real (artist-made) characters in ../shared/data/characters, by design.
#
# Hand-written from ../shared/data/characters/SOURCES.md and ../shared/README.md, not from any
# network result: every pack with three or more designs has at least one design outside train,
# packs with one file are train, and a design's variants stay in one split so no test body is
# seen in training under another file name:
#   * KayKit 2.0 remodels are the KayKit 1.0 designs (new mesh, new rig); Rogue_Hooded is the
#     Rogue with a hood;
#   * mixamo_named's *Smooth files are smoothed copies of AnimatedWoman and Zombie;
#   * quaternius_rig's Male_* and Female_* are outfits on one male and one female base body.
# The first 56 files (42 designs): train 39 files, val 8, test 9 (70 / 14 / 16 %). The 130 files added
# second (127 designs; Ninja_Male_Hair and Rabbit_Green/Pink are hair variants kept with their base file)
# follow one rule, fixed before any network saw them: in each folder with three or more designs, in file-name
# order, design i is val when i % 7 == 3 (i % n for n < 7) and test when i % 7 == 5; folders of two designs
# are train. That gives train 92, val 19, test 19 files, the 42 VALID avatars 30 / 6 / 6.
# All 186 files: train 131, val 27, test 28.
# Keys are file paths relative to the rigged source's root; a file not listed here gets a
# stable hash split (characters.split_fractions) and is listed under missing.unlisted_character_files
# in the manifest.
designs:
  # KayKit Adventurers 1.0 + 2.0 (11 files, 5 designs)
  kaykit_barbarian: {split: train, files: [kaykit_adventurers/Barbarian.glb, kaykit_adventurers_2.0/Barbarian.glb]}
  kaykit_knight: {split: train, files: [kaykit_adventurers/Knight.glb, kaykit_adventurers_2.0/Knight.glb]}
  kaykit_rogue: {split: train, files: [kaykit_adventurers/Rogue.glb, kaykit_adventurers_2.0/Rogue.glb,
                                       kaykit_adventurers/Rogue_Hooded.glb, kaykit_adventurers_2.0/Rogue_Hooded.glb]}
  kaykit_ranger: {split: val, files: [kaykit_adventurers_2.0/Ranger.glb]}
  kaykit_mage: {split: test, files: [kaykit_adventurers/Mage.glb, kaykit_adventurers_2.0/Mage.glb]}
  # mixamo_named (5 files, 3 designs)
  mixamo_animated_woman: {split: train, files: [mixamo_named/AnimatedWoman.fbx, mixamo_named/AnimatedWomanSmooth.fbx]}
  mixamo_zombie: {split: val, files: [mixamo_named/Zombie.fbx, mixamo_named/ZombieSmooth.fbx]}
  mixamo_animated_human: {split: test, files: [mixamo_named/AnimatedHuman.fbx]}
  # quaternius_rig (12 files, 6 designs)
  qrig_male: {split: train, files: [quaternius_rig/Male_Casual.fbx, quaternius_rig/Male_LongSleeve.fbx,
                                    quaternius_rig/Male_Shirt.fbx, quaternius_rig/Male_Suit.fbx]}
  qrig_female: {split: train, files: [quaternius_rig/Female_Alternative.fbx, quaternius_rig/Female_Casual.fbx,
                                      quaternius_rig/Female_Dress.fbx, quaternius_rig/Female_TankTop.fbx]}
  qrig_robot: {split: train, files: [quaternius_rig/Robot.fbx]}
  qrig_goblin: {split: val, files: [quaternius_rig/Goblin.fbx]}
  qrig_cowboy: {split: test, files: [quaternius_rig/Cowboy.fbx]}
  qrig_alien: {split: test, files: [quaternius_rig/Alien.fbx]}
  # Quaternius Ultimate Animated Characters (8 files, 8 designs)
  uac_cow: {split: train, files: [quaternius_ultimate_animated_characters/Cow.gltf]}
  uac_cowboy_female: {split: train, files: [quaternius_ultimate_animated_characters/Cowboy_Female.gltf]}
  uac_cowboy_hair: {split: train, files: [quaternius_ultimate_animated_characters/Cowboy_Hair.gltf]}
  uac_kimono_female: {split: train, files: [quaternius_ultimate_animated_characters/Kimono_Female.gltf]}
  uac_knight_golden_male: {split: train, files: [quaternius_ultimate_animated_characters/Knight_Golden_Male.gltf]}
  uac_zombie_male: {split: train, files: [quaternius_ultimate_animated_characters/Zombie_Male.gltf]}
  uac_ninja_sand_female: {split: val, files: [quaternius_ultimate_animated_characters/Ninja_Sand_Female.gltf]}
  uac_zombie_female: {split: test, files: [quaternius_ultimate_animated_characters/Zombie_Female.gltf]}
  # Quaternius knight 2018 (1 file)
  knight_2018: {split: train, files: [quaternius_knight_2018/KnightCharacter.fbx]}
  # Quaternius fruit characters (5 files, 5 designs)
  fruit_avocado: {split: train, files: [quaternius_fruit_characters/Avocado.fbx]}
  fruit_banana: {split: train, files: [quaternius_fruit_characters/Banana.fbx]}
  fruit_pineapple: {split: train, files: [quaternius_fruit_characters/Pineapple.fbx]}
  fruit_peach: {split: val, files: [quaternius_fruit_characters/Peach.fbx]}
  fruit_watermelon: {split: test, files: [quaternius_fruit_characters/Watermelon.fbx]}
  # Quaternius Ultimate Modular Women, glTF (3 files) and GLB (6 files): one pack, 9 designs
  umw_adventurer: {split: train, files: [quaternius_ultimate_modular_women/Adventurer.gltf]}
  umw_witch: {split: train, files: [quaternius_ultimate_modular_women/Witch.gltf]}
  umw_scifi: {split: val, files: [quaternius_ultimate_modular_women/SciFi.gltf]}
  umw_casual: {split: train, files: [quaternius_ultimate_modular_women_glb/Casual.glb]}
  umw_medieval: {split: train, files: [quaternius_ultimate_modular_women_glb/Medieval.glb]}
  umw_suit: {split: train, files: [quaternius_ultimate_modular_women_glb/Suit.glb]}
  umw_worker: {split: train, files: [quaternius_ultimate_modular_women_glb/Worker.glb]}
  umw_punk: {split: val, files: [quaternius_ultimate_modular_women_glb/Punk.glb]}
  umw_formal: {split: test, files: [quaternius_ultimate_modular_women_glb/Formal.glb]}
  # Quaternius mech pack (3 files, 3 designs)
  mech_george: {split: train, files: [quaternius_mech_pack/George.glb]}
  mech_mike: {split: train, files: [quaternius_mech_pack/Mike.glb]}
  mech_stan: {split: test, files: [quaternius_mech_pack/Stan.glb]}
  # single-file packs
  cyberpunk_character: {split: train, files: [quaternius_cyberpunk_kit/Character.glb]}
  platformer_character: {split: train, files: [quaternius_platformer_game_kit/Character_HumanoidRig.glb]}
  # kaykit_skeletons_1_1 (4 files, 4 designs)
  kskel_skeleton_mage: {split: train, files: [kaykit_skeletons_1_1/Skeleton_Mage.glb]}
  kskel_skeleton_minion: {split: test, files: [kaykit_skeletons_1_1/Skeleton_Minion.glb]}
  kskel_skeleton_rogue: {split: train, files: [kaykit_skeletons_1_1/Skeleton_Rogue.glb]}
  kskel_skeleton_warrior: {split: val, files: [kaykit_skeletons_1_1/Skeleton_Warrior.glb]}
  # quaternius_cube_world (4 files, 4 designs)
  cube_character_female_1: {split: train, files: [quaternius_cube_world/Character_Female_1.gltf]}
  cube_character_female_2: {split: test, files: [quaternius_cube_world/Character_Female_2.gltf]}
  cube_character_male_1: {split: train, files: [quaternius_cube_world/Character_Male_1.gltf]}
  cube_character_male_2: {split: val, files: [quaternius_cube_world/Character_Male_2.gltf]}
  # quaternius_modular_outfits_fantasy (2 files, 2 designs)
  mof_female_ranger: {split: train, files: [quaternius_modular_outfits_fantasy/Female_Ranger.gltf]}
  mof_male_ranger: {split: train, files: [quaternius_modular_outfits_fantasy/Male_Ranger.gltf]}
  # quaternius_pirate_kit (6 files, 6 designs)
  pirate_characters_anne: {split: train, files: [quaternius_pirate_kit/Characters_Anne.gltf]}
  pirate_characters_captain_barbarossa: {split: train, files: [quaternius_pirate_kit/Characters_Captain_Barbarossa.gltf]}
  pirate_characters_henry: {split: train, files: [quaternius_pirate_kit/Characters_Henry.gltf]}
  pirate_characters_mako: {split: val, files: [quaternius_pirate_kit/Characters_Mako.gltf]}
  pirate_characters_sharky: {split: train, files: [quaternius_pirate_kit/Characters_Sharky.gltf]}
  pirate_characters_skeleton: {split: test, files: [quaternius_pirate_kit/Characters_Skeleton.gltf]}
  # quaternius_rpg_characters (6 files, 6 designs)
  rpg_cleric: {split: train, files: [quaternius_rpg_characters/Cleric.glb]}
  rpg_monk: {split: train, files: [quaternius_rpg_characters/Monk.glb]}
  rpg_ranger: {split: train, files: [quaternius_rpg_characters/Ranger.glb]}
  rpg_rogue: {split: val, files: [quaternius_rpg_characters/Rogue.glb]}
  rpg_warrior: {split: train, files: [quaternius_rpg_characters/Warrior.glb]}
  rpg_wizard: {split: test, files: [quaternius_rpg_characters/Wizard.glb]}
  # quaternius_sushi_restaurant_kit (4 files, 2 designs)
  sushi_panda: {split: train, files: [quaternius_sushi_restaurant_kit/Panda.gltf]}
  sushi_rabbit_blond: {split: train, files: [quaternius_sushi_restaurant_kit/Rabbit_Blond.gltf, quaternius_sushi_restaurant_kit/Rabbit_Green.gltf, quaternius_sushi_restaurant_kit/Rabbit_Pink.gltf]}
  # quaternius_ultimate_animated_characters_extra (35 files, 34 designs)
  uacx_basecharacter: {split: train, files: [quaternius_ultimate_animated_characters_extra/BaseCharacter.gltf]}
  uacx_casual2_female: {split: train, files: [quaternius_ultimate_animated_characters_extra/Casual2_Female.gltf]}
  uacx_casual2_male: {split: train, files: [quaternius_ultimate_animated_characters_extra/Casual2_Male.gltf]}
  uacx_casual3_female: {split: val, files: [quaternius_ultimate_animated_characters_extra/Casual3_Female.gltf]}
  uacx_casual3_male: {split: train, files: [quaternius_ultimate_animated_characters_extra/Casual3_Male.gltf]}
  uacx_casual_bald: {split: test, files: [quaternius_ultimate_animated_characters_extra/Casual_Bald.gltf]}
  uacx_casual_female: {split: train, files: [quaternius_ultimate_animated_characters_extra/Casual_Female.gltf]}
  uacx_casual_male: {split: train, files: [quaternius_ultimate_animated_characters_extra/Casual_Male.gltf]}
  uacx_chef_female: {split: train, files: [quaternius_ultimate_animated_characters_extra/Chef_Female.gltf]}
  uacx_chef_male: {split: train, files: [quaternius_ultimate_animated_characters_extra/Chef_Male.gltf]}
  uacx_doctor_female_old: {split: val, files: [quaternius_ultimate_animated_characters_extra/Doctor_Female_Old.gltf]}
  uacx_doctor_female_young: {split: train, files: [quaternius_ultimate_animated_characters_extra/Doctor_Female_Young.gltf]}
  uacx_doctor_male_old: {split: test, files: [quaternius_ultimate_animated_characters_extra/Doctor_Male_Old.gltf]}
  uacx_doctor_male_young: {split: train, files: [quaternius_ultimate_animated_characters_extra/Doctor_Male_Young.gltf]}
  uacx_elf: {split: train, files: [quaternius_ultimate_animated_characters_extra/Elf.gltf]}
  uacx_goblin_female: {split: train, files: [quaternius_ultimate_animated_characters_extra/Goblin_Female.gltf]}
  uacx_goblin_male: {split: train, files: [quaternius_ultimate_animated_characters_extra/Goblin_Male.gltf]}
  uacx_kimono_male: {split: val, files: [quaternius_ultimate_animated_characters_extra/Kimono_Male.gltf]}
  uacx_knight_golden_female: {split: train, files: [quaternius_ultimate_animated_characters_extra/Knight_Golden_Female.gltf]}
  uacx_knight_male: {split: test, files: [quaternius_ultimate_animated_characters_extra/Knight_Male.gltf]}
  uacx_ninja_male: {split: train, files: [quaternius_ultimate_animated_characters_extra/Ninja_Male.gltf, quaternius_ultimate_animated_characters_extra/Ninja_Male_Hair.gltf]}
  uacx_oldclassy_female: {split: train, files: [quaternius_ultimate_animated_characters_extra/OldClassy_Female.gltf]}
  uacx_oldclassy_male: {split: train, files: [quaternius_ultimate_animated_characters_extra/OldClassy_Male.gltf]}
  uacx_pirate_female: {split: train, files: [quaternius_ultimate_animated_characters_extra/Pirate_Female.gltf]}
  uacx_pirate_male: {split: val, files: [quaternius_ultimate_animated_characters_extra/Pirate_Male.gltf]}
  uacx_pug: {split: train, files: [quaternius_ultimate_animated_characters_extra/Pug.gltf]}
  uacx_suit_female: {split: test, files: [quaternius_ultimate_animated_characters_extra/Suit_Female.gltf]}
  uacx_suit_male: {split: train, files: [quaternius_ultimate_animated_characters_extra/Suit_Male.gltf]}
  uacx_viking_female: {split: train, files: [quaternius_ultimate_animated_characters_extra/Viking_Female.gltf]}
  uacx_viking_male: {split: train, files: [quaternius_ultimate_animated_characters_extra/Viking_Male.gltf]}
  uacx_witch: {split: train, files: [quaternius_ultimate_animated_characters_extra/Witch.gltf]}
  uacx_wizard: {split: val, files: [quaternius_ultimate_animated_characters_extra/Wizard.gltf]}
  uacx_worker_female: {split: train, files: [quaternius_ultimate_animated_characters_extra/Worker_Female.gltf]}
  uacx_worker_male: {split: test, files: [quaternius_ultimate_animated_characters_extra/Worker_Male.gltf]}
  # quaternius_ultimate_monsters_big (15 files, 15 designs)
  monster_alien: {split: train, files: [quaternius_ultimate_monsters_big/Alien.gltf]}
  monster_birb: {split: train, files: [quaternius_ultimate_monsters_big/Birb.gltf]}
  monster_bluedemon: {split: train, files: [quaternius_ultimate_monsters_big/BlueDemon.gltf]}
  monster_bunny: {split: val, files: [quaternius_ultimate_monsters_big/Bunny.gltf]}
  monster_cactoro: {split: train, files: [quaternius_ultimate_monsters_big/Cactoro.gltf]}
  monster_demon: {split: test, files: [quaternius_ultimate_monsters_big/Demon.gltf]}
  monster_dino: {split: train, files: [quaternius_ultimate_monsters_big/Dino.gltf]}
  monster_fish: {split: train, files: [quaternius_ultimate_monsters_big/Fish.gltf]}
  monster_frog: {split: train, files: [quaternius_ultimate_monsters_big/Frog.gltf]}
  monster_monkroose: {split: train, files: [quaternius_ultimate_monsters_big/Monkroose.gltf]}
  monster_mushroomking: {split: val, files: [quaternius_ultimate_monsters_big/MushroomKing.gltf]}
  monster_ninja: {split: train, files: [quaternius_ultimate_monsters_big/Ninja.gltf]}
  monster_orc: {split: test, files: [quaternius_ultimate_monsters_big/Orc.gltf]}
  monster_tribal: {split: train, files: [quaternius_ultimate_monsters_big/Tribal.gltf]}
  monster_yeti: {split: train, files: [quaternius_ultimate_monsters_big/Yeti.gltf]}
  # quaternius_ultimate_space_kit (5 files, 5 designs)
  space_astronaut_barbarathebee: {split: test, files: [quaternius_ultimate_space_kit/Astronaut_BarbaraTheBee.gltf]}
  space_astronaut_fernandotheflamingo: {split: train, files: [quaternius_ultimate_space_kit/Astronaut_FernandoTheFlamingo.gltf]}
  space_astronaut_finnthefrog: {split: train, files: [quaternius_ultimate_space_kit/Astronaut_FinnTheFrog.gltf]}
  space_astronaut_raetheredpanda: {split: val, files: [quaternius_ultimate_space_kit/Astronaut_RaeTheRedPanda.gltf]}
  space_enemy_large: {split: train, files: [quaternius_ultimate_space_kit/Enemy_Large.gltf]}
  # quaternius_zombie_apocalypse_kit (7 files, 7 designs)
  zapo_characters_lis_singleweapon: {split: train, files: [quaternius_zombie_apocalypse_kit/Characters_Lis_SingleWeapon.gltf]}
  zapo_characters_matt_singleweapon: {split: train, files: [quaternius_zombie_apocalypse_kit/Characters_Matt_SingleWeapon.gltf]}
  zapo_characters_sam_singleweapon: {split: train, files: [quaternius_zombie_apocalypse_kit/Characters_Sam_SingleWeapon.gltf]}
  zapo_characters_shaun_singleweapon: {split: val, files: [quaternius_zombie_apocalypse_kit/Characters_Shaun_SingleWeapon.gltf]}
  zapo_zombie_arm: {split: train, files: [quaternius_zombie_apocalypse_kit/Zombie_Arm.gltf]}
  zapo_zombie_basic: {split: test, files: [quaternius_zombie_apocalypse_kit/Zombie_Basic.gltf]}
  zapo_zombie_chubby: {split: train, files: [quaternius_zombie_apocalypse_kit/Zombie_Chubby.gltf]}
  # valid_avatars (42 files, 42 designs)
  valid_aian_f_1_casual: {split: train, files: [valid_avatars/AIAN_F_1_Casual.glb]}
  valid_aian_f_2_busi: {split: train, files: [valid_avatars/AIAN_F_2_Busi.glb]}
  valid_aian_m_1_medi: {split: train, files: [valid_avatars/AIAN_M_1_Medi.glb]}
  valid_aian_m_2_milit: {split: val, files: [valid_avatars/AIAN_M_2_Milit.glb]}
  valid_asian_f_1_util: {split: train, files: [valid_avatars/Asian_F_1_Util.glb]}
  valid_asian_f_2_casual: {split: test, files: [valid_avatars/Asian_F_2_Casual.glb]}
  valid_asian_f_3_busi: {split: train, files: [valid_avatars/Asian_F_3_Busi.glb]}
  valid_asian_m_1_medi: {split: train, files: [valid_avatars/Asian_M_1_Medi.glb]}
  valid_asian_m_2_milit: {split: train, files: [valid_avatars/Asian_M_2_Milit.glb]}
  valid_asian_m_3_util: {split: train, files: [valid_avatars/Asian_M_3_Util.glb]}
  valid_black_f_1_casual: {split: val, files: [valid_avatars/Black_F_1_Casual.glb]}
  valid_black_f_2_busi: {split: train, files: [valid_avatars/Black_F_2_Busi.glb]}
  valid_black_f_3_medi: {split: test, files: [valid_avatars/Black_F_3_Medi.glb]}
  valid_black_m_1_milit: {split: train, files: [valid_avatars/Black_M_1_Milit.glb]}
  valid_black_m_2_util: {split: train, files: [valid_avatars/Black_M_2_Util.glb]}
  valid_black_m_3_casual: {split: train, files: [valid_avatars/Black_M_3_Casual.glb]}
  valid_hispanic_f_1_busi: {split: train, files: [valid_avatars/Hispanic_F_1_Busi.glb]}
  valid_hispanic_f_2_medi: {split: val, files: [valid_avatars/Hispanic_F_2_Medi.glb]}
  valid_hispanic_f_3_milit: {split: train, files: [valid_avatars/Hispanic_F_3_Milit.glb]}
  valid_hispanic_m_1_util: {split: test, files: [valid_avatars/Hispanic_M_1_Util.glb]}
  valid_hispanic_m_2_casual: {split: train, files: [valid_avatars/Hispanic_M_2_Casual.glb]}
  valid_hispanic_m_3_busi: {split: train, files: [valid_avatars/Hispanic_M_3_Busi.glb]}
  valid_mena_f_1_medi: {split: train, files: [valid_avatars/MENA_F_1_Medi.glb]}
  valid_mena_f_2_milit: {split: train, files: [valid_avatars/MENA_F_2_Milit.glb]}
  valid_mena_m_1_util: {split: val, files: [valid_avatars/MENA_M_1_Util.glb]}
  valid_mena_m_2_casual: {split: train, files: [valid_avatars/MENA_M_2_Casual.glb]}
  valid_mena_m_3_busi: {split: test, files: [valid_avatars/MENA_M_3_Busi.glb]}
  valid_nhpi_m_1_medi: {split: train, files: [valid_avatars/NHPI_M_1_Medi.glb]}
  valid_nhpi_m_2_milit: {split: train, files: [valid_avatars/NHPI_M_2_Milit.glb]}
  valid_white_f_1_util: {split: train, files: [valid_avatars/White_F_1_Util.glb]}
  valid_white_f_2_casual: {split: train, files: [valid_avatars/White_F_2_Casual.glb]}
  valid_white_f_3_busi: {split: val, files: [valid_avatars/White_F_3_Busi.glb]}
  valid_white_m_1_medi: {split: train, files: [valid_avatars/White_M_1_Medi.glb]}
  valid_white_m_2_milit: {split: test, files: [valid_avatars/White_M_2_Milit.glb]}
  valid_white_m_3_util: {split: train, files: [valid_avatars/White_M_3_Util.glb]}
  valid_x_aian_f_1_casual: {split: train, files: [valid_avatars/X_AIAN_F_1_Casual.glb]}
  valid_x_aian_m_1_busi: {split: train, files: [valid_avatars/X_AIAN_M_1_Busi.glb]}
  valid_x_mena_f_1_medi: {split: train, files: [valid_avatars/X_MENA_F_1_Medi.glb]}
  valid_x_nhpi_f_1_milit: {split: val, files: [valid_avatars/X_NHPI_F_1_Milit.glb]}
  valid_x_nhpi_f_2_util: {split: train, files: [valid_avatars/X_NHPI_F_2_Util.glb]}
  valid_x_nhpi_f_3_casual: {split: test, files: [valid_avatars/X_NHPI_F_3_Casual.glb]}
  valid_x_nhpi_m_1_busi: {split: train, files: [valid_avatars/X_NHPI_M_1_Busi.glb]}
